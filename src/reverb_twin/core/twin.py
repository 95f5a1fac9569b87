"""The digital twin: one QI for a batch of episodes (docs/design.md, 'The query-interval cycle').

Order of a QI, for every episode at once:
    1. predict   the EKF prior from the last belief and the applied action (eq. prior_error);
    2. require   xi_bar^2 = min(xi^2, 1 / eta_t) (eq. glob_qos);
    3. schedule  a scheduler picks at most C SAs (Algorithm 1 for REVERB) among the SAs whose
                 Lemma 1 power is within channel.max_power_w (all of them without a limit);
    4. observe   the true world returns the scheduled SAs' readings (:mod:`reverb_twin.core.world`);
    5. update    the EKF posterior with those readings (eq. pos_update);
    6. power     each scheduled SA transmits at its Lemma 1 power (eq. power_require).

How the twin turns readings into a belief is the scheme's belief type
(:mod:`reverb_twin.core.beliefs`): the EKF (the schemes with a filter), the oracle (Perfect: the DT
knows the true state) or least squares (Traditional: no filter, this QI's readings alone).
Under ``twin.tracked_parameters`` a filtering scheme's EKF runs on the state augmented with those
physical parameters (:mod:`reverb_twin.core.tracking`): the twin keeps the state's marginal in
``mean`` and ``cov``, as without, and the parameters' part beside it, ``parameter_mean`` (B, P)
and the joint covariance ``joint_cov`` (B, K + P, K + P). The oracle and least squares track
nothing (they have no filter); without tracked parameters ``parameter_mean`` is (B, 0) and
``joint_cov`` None.

The twin checks what it is given (batch size, shapes, index ranges) and raises ValueError naming
the argument and the expected shape. Every QI it checks that its inputs and what it produced are
finite, and raises :class:`NonFiniteError` (a ValueError) naming the episode, the QI and the
quantity, before the belief or the QI count change.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from reverb_twin.core import ekf
from reverb_twin.core.beliefs import Belief, Evidence, KalmanBelief, TrackingBelief
from reverb_twin.core.config.checks import check_covariances, check_shape
from reverb_twin.core.config.schema import Config
from reverb_twin.core.plants import Plant, make_plant
from reverb_twin.core.plants.base import action_dim, periodic, state_dim
from reverb_twin.core.radio.channel import required_power
from reverb_twin.core.radio.sensors import SensorNetwork, network_from_config
from reverb_twin.core.random_streams import RandomSource
from reverb_twin.core.scheduling.base import Schedule, meets_requirement
from reverb_twin.core.schemes import Scheme, get_scheme
from reverb_twin.core.tracking import JointBelief, ParameterTracking
from reverb_twin.core.validation import fixed_eta, validate
from reverb_twin.core.world import Observer


class NonFiniteError(ValueError):
    """A quantity of one QI is NaN or infinite; nothing of that QI was kept.

    Attributes, for a caller that words the error its own way:

    ``episode``
        The batch row (0 .. B-1) of the first episode affected. A Monte Carlo runner whose batch
        holds runs ``run_offset .. run_offset + B - 1`` names run ``run_offset + episode``.
    ``qi``
        That episode's QI: 1 for its first, in general ``qi[episode] + 1`` (the QIs it had
        completed, plus this one); 0 for the initial state given to ``reset``.
    ``quantity``
        An input (``true_state``, ``action``, ``eta``) or what the twin computed
        (``observations``, ``belief covariance``, ``belief mean``, ``power``,
        ``parameter mean``: the first of them that is not finite, since each may make the next
        one so).
    """

    def __init__(self, episode: int, qi: int, quantity: str) -> None:
        self.episode, self.qi, self.quantity = episode, qi, quantity
        super().__init__(f"non-finite {quantity} in episode {episode} at QI {qi}")


def check_count(value: object, name: str) -> int:
    """``value`` as an int >= 1 (a batch size), or a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be an integer in [1, inf), got {value!r}")
    return int(value)


def check_index(index: object, size: int, name: str = "index", empty: bool = True) -> np.ndarray:
    """Episode indices (1-D integers in [0, size), none repeated, at least one unless ``empty``)
    or a boolean mask of length ``size``, as int64 indices; a ValueError naming ``name``
    otherwise."""
    index = np.asarray(index)
    if index.dtype == bool:
        if index.shape != (size,):
            raise ValueError(
                f"a boolean {name} must have shape (B,) = ({size},), got {index.shape}"
            )
        index = np.flatnonzero(index)
    if index.ndim != 1 or (index.size and index.dtype.kind not in "iu"):
        raise ValueError(
            f"{name} must be 1-D episode indices or a boolean mask of shape (B,) = ({size},), "
            f"got {index.dtype} of shape {index.shape}"
        )
    if not (empty or index.size):
        raise ValueError(f"{name} must name at least one episode, got none")
    index = index.astype(np.int64, copy=False)
    if index.size and (index.min() < 0 or index.max() >= size):
        bad = index[(index < 0) | (index >= size)][0]
        raise ValueError(f"{name} must hold episodes in [0, {size}), got {bad}")
    repeated = np.flatnonzero(np.bincount(index, minlength=size) > 1)
    if repeated.size:
        raise ValueError(f"{name} must not repeat an episode, got {repeated[0]} more than once")
    return index


def check_finite(finite: dict[str, np.ndarray], episodes: np.ndarray, qi: np.ndarray) -> None:
    """Raise :class:`NonFiniteError` unless every entry of ``finite`` is all True.

    ``finite`` maps each quantity to a boolean array (n, ...), True where its value is finite,
    for n episodes with batch rows ``episodes`` (n,) in QIs ``qi`` (n,). The check is one
    ``all()`` per quantity; only when one fails is the first episode (then quantity) looked for.
    """
    if all(ok.all() for ok in finite.values()):
        return
    bad = np.array([~ok.reshape(len(ok), -1).all(axis=1) for ok in finite.values()])
    pos = np.flatnonzero(bad.any(axis=0))[0]
    quantity = list(finite)[np.flatnonzero(bad[:, pos])[0]]
    raise NonFiniteError(int(episodes[pos]), int(qi[pos]), quantity)


@dataclass(frozen=True)
class TwinStep:
    """What one QI produced, per episode."""

    mean: np.ndarray  # (B, K) belief mean after the update
    cov: np.ndarray  # (B, K, K) belief covariance after the update
    mask: np.ndarray  # (B, M) scheduled SAs
    order: np.ndarray  # (B, C) order of choice, -1 padded
    power: np.ndarray  # (B,) sum of the scheduled SAs' transmit powers [W]
    xi2_bar: np.ndarray  # (B, K) the requirement of this QI, xi_bar^2 = min(xi^2, 1 / eta)
    readings: np.ndarray  # (B, M, D) the SAs' readings, NaN where not scheduled
    requirement_met: np.ndarray  # (B,) bool: the belief's variances are within xi2_bar
    prior_cov: np.ndarray  # (B, K, K) the EKF prior the scheduler planned with: another
    # scheduler can be scored on the same problem (DigitalTwin.schedule of another scheme's twin)
    parameter_mean: np.ndarray | None = None  # (B, P) the tracked parameters' posterior mean


class DigitalTwin:
    """The DT of one scheme over a batch of B episodes.

    >>> twin = DigitalTwin(load_config(), scheme="reverb", batch_size=8)
    >>> world = World(twin.plant, twin.network)
    >>> out = twin.step(action, eta, world.observer(true_state, rng), rng)  # one QI, 8 episodes
    """

    def __init__(
        self,
        config: Config,
        scheme: str = "reverb",
        batch_size: int = 1,
        network: SensorNetwork | None = None,
        plant: Plant | None = None,
    ) -> None:
        spec = get_scheme(scheme)
        self.config = validate(config)
        self.scheme = scheme
        self.scheduler = spec.scheduler_for(config)
        # A fixed-eta scheme's constant eta, in the agent's range (None: eta comes with the QI).
        self.fixed_eta = fixed_eta(scheme, config.agent)
        # The twin's model: its assumed parameters and process noise, not the true world's.
        self.plant = plant or make_plant(
            config.plant.name, config.model_process_noise_cov, config.twin.model_parameters
        )
        network = network or network_from_config(config)
        if network.state_dim != state_dim(self.plant):
            raise ValueError(
                f"the network measures K = {network.state_dim} features but "
                f"the plant has K = {state_dim(self.plant)}"
            )
        # The twin's channel decides each SA's power; schedulers read it from the network.
        self.sensor_power = required_power(network.distance, config.channel)  # (M,) [W]
        self.network = network.with_power(self.sensor_power)
        self.tracker = self._tracker(spec, config)
        self.belief: Belief = self.tracker or spec.belief(self.network, periodic(self.plant))
        self.belief.check(self.network)
        self.xi2 = np.asarray(config.twin.dt_requirement, dtype=np.float64)  # xi^2 (K,)
        # C, capped at M: a scheduler sizes its (B, C) order by it, and C > M picks as C = M.
        self.max_sensors = min(config.twin.max_sensors, self.network.n_sensors)
        self.schedulable = self._schedulable(config.channel.max_power_w)  # (M,) bool
        self.batch_size = check_count(batch_size, "batch_size")
        self.reset()

    def _tracker(self, spec: Scheme, config: Config) -> TrackingBelief | None:
        """The augmented-state EKF belief, for a filtering scheme under twin.tracked_parameters;
        None otherwise (the scheme's own belief)."""
        if not config.twin.tracked_parameters or spec.belief is not KalmanBelief:
            return None
        tracking = ParameterTracking.of(self.plant, config.twin.parameter_variance)
        return TrackingBelief(self.network, periodic(self.plant), tracking)

    def _schedulable(self, limit: float | None) -> np.ndarray:
        """(M,) bool: the SAs whose Lemma 1 power is within ``limit`` [W] (None: all), the only
        ones any scheduler is shown. Refuses a limit that leaves the belief unable to work."""
        allowed = np.ones(self.network.n_sensors, dtype=bool)
        if limit is None:
            return allowed
        allowed = self.sensor_power <= limit
        if not allowed.any():
            raise ValueError(
                f"channel.max_power_w = {limit:g} W is below every SA's Lemma 1 power (the "
                f"least is {self.sensor_power.min():.4g} W): allowed "
                f"[{self.sensor_power.min():.4g}, inf) W, so that some SA can report"
            )
        try:
            self.belief.check(self.network.subset(np.flatnonzero(allowed)))
        except ValueError as err:
            raise ValueError(
                f"channel.max_power_w = {limit:g} W leaves {int(allowed.sum())} of "
                f"{len(allowed)} SAs schedulable, too few for scheme {self.scheme!r}: {err}"
            ) from None
        return allowed

    def schedule(self, prior_cov: np.ndarray, xi2_bar: np.ndarray, rng: RandomSource) -> Schedule:
        """The scheme's schedule for priors (B, K, K) and requirements (B, K), chosen among the
        schedulable SAs only; SA indices and the order are the whole network's."""
        if self.schedulable.all():
            chosen = self.scheduler(prior_cov, self.network, xi2_bar, self.max_sensors, rng)
            return self._check_schedule(chosen, prior_cov.shape)
        index = np.flatnonzero(self.schedulable)
        reachable = self.network.subset(index)
        c = min(self.max_sensors, len(index))
        chosen = self.scheduler(prior_cov, reachable, xi2_bar, c, rng)
        if not isinstance(chosen, Schedule) or np.shape(chosen.mask) != (
            len(prior_cov),
            len(index),
        ):
            self._refuse(
                f"it must return a Schedule of mask (B, M) = {(len(prior_cov), len(index))}"
            )
        return self._check_schedule(
            chosen.embedded(index, self.network, self.max_sensors), prior_cov.shape
        )

    def _refuse(self, problem: str) -> None:
        raise ValueError(
            f"scheme {self.scheme!r}'s scheduler broke the scheduler contract: {problem}"
        )

    def _check_schedule(self, chosen: object, shape: tuple[int, ...]) -> Schedule:
        """``chosen`` if it keeps the scheduler contract: a :class:`Schedule` whose boolean mask
        (B, M) picks at most C SAs per episode, all schedulable (within channel.max_power_w),
        whose order names those SAs, and whose posterior is given (a finite symmetric PSD
        (B, K, K)) or can be computed; else a ValueError naming the scheme. One vectorized pass
        per check, as the twin's others."""
        b, m = shape[0], self.network.n_sensors
        if not isinstance(chosen, Schedule) or np.shape(chosen.mask) != (b, m):
            self._refuse(f"it must return a Schedule of mask (B, M) = {(b, m)}")
        mask = np.asarray(chosen.mask)
        if mask.dtype != bool:
            self._refuse(f"its mask must be booleans, got {mask.dtype}")
        widest = int(mask.sum(axis=1).max(initial=0))
        if widest > self.max_sensors:
            self._refuse(
                f"it scheduled {widest} SAs in a QI, more than C = {self.max_sensors} "
                "(twin.max_sensors)"
            )
        unreachable = (mask & ~self.schedulable).any(axis=0)
        if unreachable.any():
            sa = int(np.flatnonzero(unreachable)[0])
            self._refuse(
                f"it scheduled SA {sa}, whose Lemma 1 power {self.sensor_power[sa]:.4g} W is over "
                f"channel.max_power_w = {self.config.channel.max_power_w:g} W"
            )
        self._check_order(chosen.order, mask)
        if not chosen.has_posterior:
            self._refuse(
                "its Schedule gives no posterior, nor the prior_cov and network to compute it"
            )
        if chosen.given_posterior is not None:  # the scheduler's own, not the EKF's
            try:
                posterior = check_shape(chosen.given_posterior, "posterior", shape, "(B, K, K)")
                check_covariances("posterior", posterior)
            except ValueError as err:
                self._refuse(str(err))
        return chosen

    def _check_order(self, order: object, mask: np.ndarray) -> None:
        """The order (B, width), -1 padded, must name each episode's scheduled SAs, each once."""
        order = np.asarray(order)
        b, m = mask.shape
        if order.ndim != 2 or len(order) != b or order.dtype.kind not in "iu":
            self._refuse(f"its order must be SA indices (B, C) = ({b}, C), -1 padded")
        named = order >= 0
        if (order >= m).any() or (order < -1).any():
            self._refuse(f"its order must hold SAs in [0, {m}) or -1")
        listed = np.zeros((b, m + 1), dtype=bool)  # column m takes the padding
        listed[np.arange(b)[:, None], np.where(named, order, m)] = True
        # The SAs named are those scheduled, and as many names as SAs: none named twice.
        if (listed[:, :m] != mask).any() or (named.sum(axis=1) != mask.sum(axis=1)).any():
            self._refuse("its order must name each scheduled SA once, and no other")

    def scheduled_power(self, mask: np.ndarray) -> np.ndarray:
        """(B,) eq. power_require summed over each episode's scheduled SAs, ``mask`` (B, M), in
        [W]. Row by row, so an episode's sum is the same in a batch of any size (a BLAS
        mask @ power rounds differently with the batch size)."""
        return np.where(mask, self.sensor_power, 0.0).sum(axis=1)

    # ---------------------------------------------------------------------------------------
    def initial_belief(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The configured initial belief, repeated n times."""
        mean = np.tile(np.asarray(self.config.twin.initial_mean, dtype=np.float64), (n, 1))
        cov = np.tile(np.diag(self.config.twin.initial_variance).astype(np.float64), (n, 1, 1))
        return mean, cov

    def reset(self, index: np.ndarray | None = None, exact_state: np.ndarray | None = None) -> None:
        """Start episodes ``index`` (all by default) afresh: initial belief, QI count 0.

        ``index`` holds episode indices or a boolean mask (B,) of the episodes to restart.
        Perfect's oracle belief starts at ``exact_state`` (len(index), K), the initial states
        its perfect sensor reads, when it is given.
        """
        k = state_dim(self.plant)
        rows = np.arange(self.batch_size) if index is None else check_index(index, self.batch_size)
        if exact_state is not None:  # checked before anything changes
            exact_state = check_shape(exact_state, "exact_state", (len(rows), k), "(len(index), K)")
            check_finite({"exact state": np.isfinite(exact_state)}, rows, np.zeros_like(rows))
        if index is None:
            self.mean, self.cov = self.initial_belief(self.batch_size)
            self.qi = np.zeros(self.batch_size, np.int64)
            self.parameter_mean = np.zeros((self.batch_size, 0))
            self.joint_cov: np.ndarray | None = None
        else:
            self.mean[rows], self.cov[rows] = self.initial_belief(len(rows))
            self.qi[rows] = 0
        if self.tracker is not None:  # the model's parameter values, with parameter_variance
            parameters, joint = self.tracker.tracking.initial(self.plant, self.cov[rows])
            if self.joint_cov is None:
                self.parameter_mean, self.joint_cov = parameters, joint
            else:
                self.parameter_mean[rows], self.joint_cov[rows] = parameters, joint
        if self.belief.starts_exact and exact_state is not None:
            self.mean[rows] = exact_state
            self.cov[rows] = 0.0

    def xi2_bar(self, eta: np.ndarray | None, batch: int | None = None) -> np.ndarray:
        """eq. glob_qos: this QI's requirement xi_bar^2 = min(xi^2, 1 / eta), per episode and
        feature (B, K); xi^2 is the DT requirement (``twin.dt_requirement``, :attr:`xi2`), and
        without eta xi_bar^2 = xi^2.

        ``eta`` (batch, K) must be positive and finite; ``batch`` defaults to B.
        """
        xi2 = np.broadcast_to(self.xi2, (batch or self.batch_size, len(self.xi2)))
        if eta is None:
            return xi2.copy()
        eta = check_shape(eta, "eta", xi2.shape, "(B, K)")
        if not ((eta > 0) & (eta < np.inf)).all():
            raise ValueError("eta must be positive and finite: allowed (0, inf)")
        return np.minimum(xi2, 1.0 / eta)

    def requirement(self, eta: np.ndarray | None, batch: int | None = None) -> np.ndarray:
        """Deprecated name of :meth:`xi2_bar` (it goes in 0.4)."""
        warnings.warn(
            "DigitalTwin.requirement is deprecated and goes in 0.4: use DigitalTwin.xi2_bar "
            "(xi_bar^2 = min(xi^2, 1 / eta); xi^2 is DigitalTwin.xi2, twin.dt_requirement)",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.xi2_bar(eta, batch)

    def step(
        self,
        action: np.ndarray,
        eta: np.ndarray | None,
        observe: Observer,
        rng: RandomSource,
        index: np.ndarray | None = None,
    ) -> TwinStep:
        """Run one QI for the batch: predict, require, schedule, observe, update, power.

        ``action`` (B, A) is the plant's action a_{t-1} since the last QI (for a plant with one
        action component, (B,) will do); ``eta`` (B, K) is the agent's requested accuracy (None
        for the schemes without it). ``observe(mask, exact)`` returns the readings of the
        scheduled SAs from the true world (:meth:`reverb_twin.core.world.World.observer`): the twin
        never sees the true state, except through a perfect sensor (Perfect's oracle).
        ``rng`` is the scheduler's random source. With ``index``, only those episodes take the
        QI (the arrays then hold just them): an episode that has ended, or waits to be reset,
        neither changes nor draws random numbers. A non-finite input or result raises
        :class:`NonFiniteError`, and the QI is not kept.
        """
        if index is None:
            rows, batch, b = slice(None), self.batch_size, "B"
            episodes = np.arange(batch)
        else:
            rows = episodes = check_index(index, self.batch_size, empty=False)
            batch, b = len(rows), "len(index)"
        k, a = state_dim(self.plant), action_dim(self.plant)
        if a == 1 and np.ndim(action) == 1:
            action = np.asarray(action)[:, None]
        action = check_shape(action, "action", (batch, a), f"({b}, A)")
        finite = {"action": np.isfinite(action)}
        if eta is not None:
            eta = check_shape(eta, "eta", (batch, k), f"({b}, K)")
            finite["eta"] = np.isfinite(eta)
        qi = self.qi[rows] + 1
        check_finite(finite, episodes, qi)
        joint_prior = None
        if self.tracker is None:
            prior_mean, prior_cov = ekf.predict(self.mean[rows], self.cov[rows], self.plant, action)
        else:  # the schedulers plan with the state's marginal of the augmented prior
            belief = JointBelief(self.mean[rows], self.parameter_mean[rows], self.joint_cov[rows])
            joint_prior = self.tracker.tracking.predict(belief, self.plant, action)
            prior_mean, prior_cov = joint_prior.mean, joint_prior.state_cov
        # A non-finite prior is the twin's own result: named here, before a scheduler sees it.
        check_finite(
            {"belief covariance": np.isfinite(prior_cov), "belief mean": np.isfinite(prior_mean)},
            episodes,
            qi,
        )
        xi2_bar = self.xi2_bar(eta, batch)
        schedule = self.schedule(prior_cov, xi2_bar, rng)
        seen = observe(schedule.mask, self.belief.starts_exact)
        m, d = self.network.n_sensors, self.network.H.shape[1]
        readings = check_shape(seen.values, "readings", (batch, m, d), f"({b}, M, D)")
        finite = {"observations": np.isfinite(readings) | ~schedule.mask[..., None]}
        if self.belief.starts_exact:
            exact = check_shape(seen.exact_state, "exact_state", (batch, k), f"({b}, K)")
            finite["exact state"] = np.isfinite(exact)
        check_finite(finite, episodes, qi)
        evidence = Evidence(
            prior_mean, prior_cov, schedule, readings, seen.exact_state, joint_prior
        )
        if self.tracker is None:
            mean, cov = self.belief.update(evidence)
            joint = None
        else:
            joint = self.tracker.update_joint(evidence)
            mean, cov = joint.mean, joint.state_cov
        power = self.scheduled_power(schedule.mask)
        finite = {
            # before the mean, which it makes non-finite
            "belief covariance": np.isfinite(cov if joint is None else joint.cov),
            "belief mean": np.isfinite(mean),
            "power": np.isfinite(power),
        }
        if joint is not None:
            finite["parameter mean"] = np.isfinite(joint.parameters)
        check_finite(finite, episodes, qi)
        self.mean[rows], self.cov[rows] = mean, cov
        if joint is not None:
            self.parameter_mean[rows], self.joint_cov[rows] = joint.parameters, joint.cov
        self.qi[rows] = qi
        return TwinStep(
            mean=mean,
            cov=cov,
            mask=schedule.mask,
            order=schedule.order,
            power=power,
            xi2_bar=xi2_bar,
            readings=readings,
            requirement_met=meets_requirement(cov, xi2_bar),
            prior_cov=prior_cov,
            parameter_mean=None if joint is None else joint.parameters,
        )
