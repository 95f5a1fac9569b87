"""Where a controller comes from, and the one function that builds it, for ``evaluate``,
``reproduce``, a sweep and a calibration alike, on the driver and on every worker.

A controller's source (:class:`ControllerSource`) is one of :data:`SOURCES`:

- ``heuristic``: the energy-pumping controller (:mod:`reverb_twin.agents.heuristic`);
- ``shipped``: a policy the package ships for the scheme and plant, of one training seed
  (:func:`shipped_seed_path`; the lowest, :func:`shipped_policy_path`, unless one is named);
- ``file``: a policy file of one's own;
- ``train``: a policy the study trains itself (``reproduce --train``, a sweep's default), whose
  bytes the study hands over.

Each scheme acts with its own policy, trained for that scheme under a compatible config
(:data:`~reverb_twin.agents.policy_file.COMPATIBLE_SECTIONS`), unless the source names a
``policy_scheme``: that scheme's policy then acts for every scheme, shown each scheme's own
state part (:class:`~reverb_twin.agents.state_only.StateOnlyPolicy`), its config unchecked (the
sensing may differ on purpose: the calibration's ``controller = "perfect-policy"``).

The spellings a user writes map to sources in one place, :func:`source_named`: the CLI's
``--heuristic``, ``--train`` and ``--policy``, and the specs' ``controller`` (with a
calibration's ``policy``). On the driver, :func:`resolve_controller` turns (source, scheme,
config[, policy bytes]) into a controller and checks that it fits; a task carries a
:class:`PortableController` (the source and the policy's bytes,
:class:`~reverb_twin.agents.transport.PolicyBytes`), which a worker builds with the same
function, loading each policy once per process.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from reverb_twin.agents.base import Controller
from reverb_twin.agents.heuristic import EnergyPumpingController
from reverb_twin.agents.policy_file import (
    PolicyError,
    TrainedPolicy,
    check_fit,
    file_name,
    read_policy_file,
    shipped_policy_path,
    shipped_seed_path,
)
from reverb_twin.agents.state_only import StateOnlyPolicy
from reverb_twin.agents.transport import PolicyBytes
from reverb_twin.core.config.schema import Config

SOURCES = ("heuristic", "shipped", "file", "train")
"""Where a controller comes from (module doc)."""
BORROWED = {"perfect-policy": "perfect"}
"""Spellings of a policy acting for every scheme -> the scheme whose policy it is: the shipped
one, or the policy file given with the spelling."""
SPELLINGS = (*SOURCES, *BORROWED)
"""Every name :func:`source_named` knows; each command and spec allows some of them."""


@dataclass(frozen=True)
class ControllerSource:
    """Where the controller of a scheme comes from: ``kind`` (one of :data:`SOURCES`), the
    policy file of kind ``file`` (None where its bytes travel instead) and ``policy_scheme``,
    the scheme whose policy acts for every scheme (None: each scheme's own; module doc), and
    ``seed``, the training seed of a shipped policy (None: the lowest shipped)."""

    kind: str
    path: Path | None = None
    policy_scheme: str | None = None
    seed: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in SOURCES:
            raise ValueError(f"controller = {self.kind!r} is unknown: allowed {', '.join(SOURCES)}")


def source_named(
    name: str,
    path: str | Path | None = None,
    allowed: tuple[str, ...] = SPELLINGS,
    field: str = "controller",
) -> ControllerSource:
    """The source a user's spelling ``name`` stands for, one of ``allowed`` (a kind of
    :data:`SOURCES` or a key of :data:`BORROWED`); ``path`` is the policy file that comes with
    it (kind ``file``, or a borrowed policy's own file). A one-line error names ``field``."""
    if name not in allowed:
        raise ValueError(f"{field} = {name!r} is unknown: allowed {', '.join(allowed)}")
    path = None if path is None else Path(path)
    if name in BORROWED:
        return ControllerSource("shipped" if path is None else "file", path, BORROWED[name])
    if (name == "file") != (path is not None):
        needs = "needs a policy file" if name == "file" else "takes no policy file"
        raise ValueError(f"{field} = {name!r} {needs}")
    return ControllerSource(name, path)


def read_policy(
    source: ControllerSource, plant: str, scheme: str | None = None
) -> PolicyBytes | None:
    """The bytes of the policy ``source`` gives ``scheme`` (or its ``policy_scheme``) on
    ``plant``; None for the heuristic. A trained policy's bytes come from the study."""
    if source.kind == "heuristic":
        return None
    owner = source.policy_scheme or scheme
    if source.kind == "train":
        raise ValueError(
            f"controller = 'train': the {owner} policy is trained by the study, which hands "
            "its bytes"
        )
    path = source.path
    if source.kind == "shipped":
        if source.seed is None:
            path = shipped_policy_path(owner, plant)
        else:
            path = shipped_seed_path(owner, source.seed, plant)
        if not path.is_file():
            seed = "" if source.seed is None else f" of training seed {source.seed}"
            raise PolicyError(f"no policy{seed} for {owner!r} on {plant} is shipped")
    if path is None:
        raise ValueError("controller = 'file' needs a policy file")
    if source.policy_scheme is None:
        name = file_name(path)
    else:  # what the calibration has always called it
        name = f"the {source.policy_scheme}-policy controller's policy file"
    return PolicyBytes.of(read_policy_file(path), name)


def resolve_controller(
    source: ControllerSource,
    scheme: str,
    config: Config,
    policy: PolicyBytes | None = None,
    check: bool = True,
) -> Controller:
    """The controller ``source`` gives ``scheme`` under ``config``. ``policy`` holds its policy's
    bytes (default: :func:`read_policy`; a trained policy's must be given).

    With ``check``, a policy of another scheme than the one it acts for (or than
    ``policy_scheme``), or one trained under an incompatible config, is refused with a one-line
    :class:`PolicyError`, as is a heuristic unfit for the plant. A worker builds its task's
    controller without (:class:`PortableController`): the driver checked it.
    """
    if source.kind == "heuristic":
        return EnergyPumpingController(scheme, config)
    if policy is None:
        policy = read_policy(source, config.plant.name, scheme)
    trained = policy.load()
    if source.policy_scheme is None:
        if check:
            check_fit(policy.name, trained.scheme, trained.config, scheme, config)
        return trained
    if check:
        check_fit(policy.name, trained.scheme, trained.config, source.policy_scheme)
    return StateOnlyPolicy.for_scheme(trained, scheme, config)


@dataclass(frozen=True)
class PortableController:
    """A controller on its way to a worker: its source and its policy's bytes (None for the
    heuristic). :meth:`build` makes it there, loading the policy once per process."""

    source: ControllerSource
    policy: PolicyBytes | None = None

    def build(self, scheme: str, config: Config) -> Controller:
        """The controller for ``scheme`` under ``config``, rebuilt in this (worker) process."""
        return resolve_controller(self.source, scheme, config, self.policy, check=False)


def portable(controller: Controller) -> Controller | PortableController:
    """What carries ``controller`` to a worker: a trained policy (its own, or acting for another
    scheme) as its policy file's bytes, checked again where they are loaded; any other
    controller as it is."""
    if isinstance(controller, TrainedPolicy):
        return PortableController(ControllerSource("file"), PolicyBytes.of_policy(controller))
    if isinstance(controller, StateOnlyPolicy):
        inner = controller.policy
        source = ControllerSource("file", policy_scheme=inner.scheme)
        return PortableController(source, PolicyBytes.of_policy(inner))
    return controller
