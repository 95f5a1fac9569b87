"""Gymnasium registration, checked the way a user meets it: in a fresh interpreter that never
imports reverb_twin itself.

Gymnasium 1.x loads no plugins (its entry-point plugin system was removed in 1.0), so the
supported way to reach an env of a package not yet imported is the ``module:ID`` form of
``gymnasium.make``: Gymnasium imports ``reverb_twin.envs``, which registers one ID per plant.

One subprocess runs every case (each registered plant's ID x the five schemes) and reports them
as JSON; the tests below judge that report. References: Gymnasium's own ``check_env``, its
``make_vec`` and its spec.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.slow  # every test judges one fresh interpreter's report

SCHEMES = ("reverb", "perfect", "cost", "error", "traditional")
LIMIT = 37  # an odd step limit, far from every plant's default

SCRIPT = textwrap.dedent(
    """
    import json, sys, warnings

    import gymnasium as gym
    import numpy as np
    from gymnasium.utils.env_checker import check_env

    SCHEMES, LIMIT = {schemes!r}, {limit!r}
    report = {{"imported_first": "reverb_twin" in sys.modules, "cases": []}}
    # The module:ID form: Gymnasium imports reverb_twin.envs, which registers the IDs.
    first = gym.make("reverb_twin.envs:reverb_twin/MountainCarTwin-v0", scheme="reverb")
    envs = sys.modules["reverb_twin.envs"]
    report["ids"] = sorted(i for i in gym.registry if i.startswith("reverb_twin/"))
    plants = sys.modules["reverb_twin.core.plants"].PLANTS
    report["expected_ids"] = {{p: envs.env_id(p) for p in plants}}
    report["unavailable"] = envs.registration.unavailable


    def messages(caught):
        return [str(w.message) for w in caught]


    def episode_length(env, action, cap):
        env.reset(seed=0)
        for step in range(1, cap + 1):
            *_, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                return step, bool(truncated)
        return cap, False


    for env_id in report["ids"]:
        for scheme in SCHEMES:
            case = {{"id": env_id, "scheme": scheme}}
            env = gym.make(env_id, scheme=scheme)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                check_env(env.unwrapped)  # also makes and renders an rgb_array env from its spec
            case["checker_warnings"] = messages(caught)
            case["spec_steps"] = env.spec.max_episode_steps
            case["config_steps"] = env.unwrapped.config.plant.max_episode_steps
            case["plant"] = env.unwrapped.config.plant.name

            short = gym.make(env_id, scheme=scheme, overrides={{"plant.max_episode_steps": LIMIT}})
            zero = np.zeros(short.action_space.shape, dtype=np.float32)
            case["short_spec_steps"] = short.spec.max_episode_steps
            case["short_episode"] = episode_length(short, zero, 3 * LIMIT)

            vec = gym.make_vec(
                env_id, num_envs=3, vectorization_mode="vector_entry_point", scheme=scheme,
                overrides={{"plant.max_episode_steps": LIMIT}},
            )
            case["vector_class"] = f"{{type(vec).__module__}}.{{type(vec).__qualname__}}"
            obs, _ = vec.reset(seed=1)
            case["vector_obs_shape"] = list(obs.shape)
            case["single_obs_shape"] = list(env.observation_space.shape)
            actions = np.zeros((3, *short.action_space.shape), dtype=np.float32)
            truncated_at = [t for t in range(1, LIMIT + 1) if vec.step(actions)[3].all()]
            case["vector_truncated_at"] = truncated_at

            drawn = gym.make(env_id, scheme=scheme, render_mode="rgb_array")
            drawn.reset(seed=2)
            drawn.step(np.ones(drawn.action_space.shape, dtype=np.float32))
            frame = drawn.render()
            case["frame_shape"] = list(frame.shape)
            case["frame_dtype"] = str(frame.dtype)
            case["frame_colours"] = len(np.unique(frame.reshape(-1, 3), axis=0))
            report["cases"].append(case)

    report["heavy_after_envs"] = [m for m in ("torch", "stable_baselines3") if m in sys.modules]
    aliases = {{}}
    for old, new in (
        ("MountainCarTwinEnv", "TwinEnv"),
        ("MountainCarTwinVectorEnv", "TwinVectorEnv"),
        ("MountainCarTwinVecEnv", "TwinVecEnv"),
    ):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            value = getattr(envs, old)
        aliases[old] = {{
            "same": value is getattr(envs, new),
            "warnings": [(w.category.__name__, str(w.message)) for w in caught],
        }}
    report["aliases"] = aliases
    print(json.dumps(report))
    """
).format(schemes=SCHEMES, limit=LIMIT)


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> dict:
    """Run every case once in a fresh interpreter (outside the repository's folder)."""
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        cwd=tmp_path_factory.mktemp("fresh"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def cases(report: dict):
    assert report["cases"], "no registered ID was checked"
    return report["cases"]


def test_ids_come_from_the_plant_registry(report):
    assert not report["imported_first"]
    assert report["expected_ids"]["mountain_car"] == "reverb_twin/MountainCarTwin-v0"
    if "pendulum" in report["expected_ids"]:
        assert report["expected_ids"]["pendulum"] == "reverb_twin/PendulumTwin-v0"
    registered = {p: i for p, i in report["expected_ids"].items() if p not in report["unavailable"]}
    assert report["ids"] == sorted(registered.values())
    assert "mountain_car" in registered
    checked = {(c["id"], c["scheme"]) for c in cases(report)}
    assert checked == {(i, s) for i in registered.values() for s in SCHEMES}
    for case in cases(report):
        assert report["expected_ids"][case["plant"]] == case["id"]


def test_every_plant_has_an_id(report):
    """A plant is left out only while its default config cannot load; say so, don't fail."""
    if report["unavailable"]:
        pytest.xfail(f"plants without an ID: {report['unavailable']}")
    assert set(report["expected_ids"].values()) == set(report["ids"])


def test_gymnasiums_env_checker_passes_without_a_warning(report):
    for case in cases(report):
        assert case["checker_warnings"] == [], case


def test_step_limit_is_the_configs_and_an_override_is_honoured(report):
    for case in cases(report):
        assert case["spec_steps"] == case["config_steps"], case
        assert case["short_spec_steps"] == LIMIT
        assert case["short_episode"] == [LIMIT, True], case
        assert case["vector_truncated_at"] == [LIMIT], case


def test_vector_entry_point_is_the_native_vector_env(report):
    for case in cases(report):
        assert case["vector_class"] == "reverb_twin.envs.vector.TwinVectorEnv"
        assert case["vector_obs_shape"] == [3, *case["single_obs_shape"]]


def test_rgb_array_frame_is_an_image_and_not_blank(report):
    for case in cases(report):
        height, width, channels = case["frame_shape"]
        assert channels == 3 and height >= 240 and width >= 320, case
        assert case["frame_dtype"] == "uint8"
        assert case["frame_colours"] > 50, case


def test_making_the_envs_imports_neither_torch_nor_stable_baselines3(report):
    assert report["heavy_after_envs"] == []


def test_deprecated_aliases_warn_and_name_the_new_class(report):
    for old, new in (
        ("MountainCarTwinEnv", "TwinEnv"),
        ("MountainCarTwinVectorEnv", "TwinVectorEnv"),
        ("MountainCarTwinVecEnv", "TwinVecEnv"),
    ):
        alias = report["aliases"][old]
        assert alias["same"]
        assert alias["warnings"], old
        for category, message in alias["warnings"]:
            assert category == "DeprecationWarning"
            assert f"{old} is deprecated" in message and f"use {new}," in message
