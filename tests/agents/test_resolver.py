"""The controller resolver: each source builds the controller that evaluate, reproduce, a sweep
and a calibration built before it (the heuristic, the shipped policy, a policy file, a trained
policy's bytes, the Perfect policy on each scheme's state), one vocabulary of spellings, and a
bad source refused in one line that names the field."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from reverb_twin.agents import EnergyPumpingController, TrainedPolicy, load_policy
from reverb_twin.agents.policy_file import PolicyError, policy_from_bytes, shipped_policy_path
from reverb_twin.agents.resolver import (
    ControllerSource,
    PortableController,
    portable,
    read_policy,
    resolve_controller,
    source_named,
)
from reverb_twin.agents.state_only import StateOnlyPolicy
from reverb_twin.agents.transport import PolicyBytes
from reverb_twin.core.loading import load_config
from reverb_twin.studies.reproduce import reproduce

OBS = np.random.default_rng(0).uniform(-1.0, 1.0, (6, 4)).astype(np.float32)
"""A batch of observations of Error-based on Mountain Car: the state, then its log-std."""


@pytest.fixture(scope="module")
def config():
    return load_config()


def _same_policy(a: TrainedPolicy, b: TrainedPolicy, obs: np.ndarray) -> None:
    assert isinstance(a, TrainedPolicy) and isinstance(b, TrainedPolicy)
    assert a.scheme == b.scheme and a.describe() == b.describe()
    np.testing.assert_array_equal(a.act(obs), b.act(obs))


# --- each source gives the controller the old code gave ---------------------------------------
def test_the_heuristic(config):
    built = resolve_controller(source_named("heuristic"), "reverb", config)
    old = EnergyPumpingController("reverb", config)
    assert isinstance(built, EnergyPumpingController)
    obs = np.random.default_rng(1).uniform(-1.0, 1.0, (6, 4))
    np.testing.assert_array_equal(built.act(obs), old.act(obs))
    assert read_policy(source_named("heuristic"), "mountain_car") is None


def test_the_shipped_policy_is_load_policy_of_the_shipped_file(config):
    built = resolve_controller(source_named("shipped"), "error", config)
    _same_policy(built, load_policy(shipped_policy_path("error"), config, "error"), OBS)
    bytes_ = read_policy(source_named("shipped"), "mountain_car", "error")
    assert bytes_.data == shipped_policy_path("error").read_bytes()
    assert bytes_.name == f"policy file {str(shipped_policy_path('error'))!r}"


def test_a_policy_file_is_load_policy_of_it(config, tmp_path):
    path = shutil.copy(shipped_policy_path("error"), tmp_path / "mine.zip")
    built = resolve_controller(source_named("file", path), "error", config)
    _same_policy(built, load_policy(path, config, "error"), OBS)


def test_a_trained_policy_is_built_from_the_bytes_the_study_hands(config):
    data = shipped_policy_path("error").read_bytes()
    handed = PolicyBytes.of(data, "the error policy of seed 0")
    built = resolve_controller(source_named("train"), "error", config, handed)
    _same_policy(built, policy_from_bytes(data, config, "error"), OBS)
    with pytest.raises(ValueError, match=r"^controller = 'train': the error policy is trained"):
        resolve_controller(source_named("train"), "error", config)


def test_the_calibration_s_perfect_policy_acts_on_each_scheme_s_state(config, tmp_path):
    perfect = load_policy(shipped_policy_path("perfect"))
    shipped = source_named("perfect-policy", allowed=("heuristic", "perfect-policy"))
    assert shipped == ControllerSource("shipped", None, "perfect")
    path = shutil.copy(shipped_policy_path("perfect"), tmp_path / "p.zip")
    named = source_named("perfect-policy", path, allowed=("perfect-policy",))
    assert named == ControllerSource("file", path, "perfect")
    # Its config is not checked: a calibration changes the sensing under the same controller.
    trial = config.with_overrides({"network.noise_distance_weight": 0.3})
    for source in (shipped, named):
        built = resolve_controller(source, "error", trial)
        assert isinstance(built, StateOnlyPolicy) and built.state_columns == 2
        np.testing.assert_array_equal(built.act(OBS), perfect.act(OBS[:, :2]))


def test_each_scheme_s_own_policy_is_checked_against_the_config(config):
    other = config.with_overrides({"plant.max_episode_steps": 60})
    with pytest.raises(PolicyError, match=r"trained under another config.*max_episode_steps"):
        resolve_controller(source_named("shipped"), "error", other)
    # A worker builds without: the driver checked it.
    source = PortableController(
        source_named("shipped"), read_policy(source_named("shipped"), "mountain_car", "error")
    )
    assert isinstance(source.build("error", other), TrainedPolicy)


# --- a task's controller travels as its source and bytes ---------------------------------------
def test_portable_controllers_build_the_same_controller_on_a_worker(config):
    policy = load_policy(shipped_policy_path("error"), config, "error")
    carried = portable(policy)
    assert isinstance(carried, PortableController) and carried.source.kind == "file"
    assert carried.policy.data[:2] == b"PK"  # a policy file's bytes (a zip), not a pickle
    _same_policy(carried.build("error", config), policy, OBS)
    wrapped = StateOnlyPolicy.for_scheme(
        load_policy(shipped_policy_path("perfect")), "error", config
    )
    rebuilt = portable(wrapped).build("error", config)
    assert isinstance(rebuilt, StateOnlyPolicy)
    np.testing.assert_array_equal(rebuilt.act(OBS), wrapped.act(OBS))
    heuristic = EnergyPumpingController("error", config)
    assert portable(heuristic) is heuristic  # it pickles as it is


# --- bad sources: one line naming the field ----------------------------------------------------
@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: source_named("magic"), "controller = 'magic' is unknown: allowed heuristic, "),
        (
            lambda: source_named("file", allowed=("train", "heuristic", "shipped")),
            "controller = 'file' is unknown: allowed train, heuristic, shipped",
        ),
        (lambda: source_named("file"), "controller = 'file' needs a policy file"),
        (lambda: source_named("shipped", "x.zip"), "controller = 'shipped' takes no policy file"),
        (lambda: source_named("x", field="--policy"), "--policy = 'x' is unknown"),
        (lambda: ControllerSource("trained"), "controller = 'trained' is unknown: allowed "),
    ],
)
def test_a_bad_spelling_is_refused_naming_the_field(call, message):
    with pytest.raises(ValueError) as err:
        call()
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_bad_sources_are_refused_in_one_line(config, tmp_path):
    pendulum = load_config(overrides={"plant.name": "pendulum"})
    cases = [
        (
            source_named("shipped"),
            "optimal",
            pendulum,
            "no policy for 'optimal' on pendulum is shipped",
        ),
        (source_named("heuristic"), "error", pendulum, "heuristic drives mountain_car"),
        (source_named("file", tmp_path / "nope.zip"), "error", config, "does not exist"),
        (
            source_named("file", shipped_policy_path("perfect")),
            "error",
            config,
            f"policy file {str(shipped_policy_path('perfect'))!r} was trained for scheme "
            "'perfect', not 'error'",
        ),
        (
            source_named("perfect-policy", shipped_policy_path("error"), ("perfect-policy",)),
            "error",
            config,
            "the perfect-policy controller's policy file was trained for scheme 'error'",
        ),
        (
            source_named("perfect-policy", allowed=("perfect-policy",)),
            "reverb",
            config,
            "the perfect policy cannot act for scheme 'reverb': its actions",
        ),
    ]
    for source, scheme, cfg, message in cases:
        with pytest.raises(ValueError) as err:
            resolve_controller(source, scheme, cfg)
        assert message in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_reproduce_names_its_controller_field(tmp_path):
    with pytest.raises(ValueError, match=r"^controller = 'magic' is unknown: allowed shipped, "):
        reproduce(tmp_path, runs=2, schemes=["error"], controller="magic", progress=False)
    assert not tmp_path.joinpath("manifest.json").exists()
