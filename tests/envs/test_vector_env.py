"""The native vector envs step N episodes as one batch; they must give exactly the transitions of
N single envs, across autoresets, under both autoreset conventions.

References: N single ``TwinEnv`` driven by hand, Gymnasium's ``SyncVectorEnv``
(next-step autoreset) and Stable-Baselines3's ``DummyVecEnv`` over ``Monitor``-wrapped single
envs (same-step autoreset, ``terminal_observation``, episode statistics).

"Exactly" up to the last bit of float64: BLAS multiplies a (4, 2) batch of process noise by
its factor with other roundings than a (1, 2) one, about 1e-16 relative. So floats compare to
1e-12 relative (float32 observations to 1e-6), and every discrete outcome (selected SAs,
terminated, truncated, autoreset) exactly.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
from gymnasium.spaces import Box
from gymnasium.vector import SyncVectorEnv
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.envs import TwinEnv, TwinVecEnv, TwinVectorEnv

SHORT = {"plant.max_episode_steps": 25}  # many autoresets in a few steps
N, STEPS, SEED = 4, 80, 123


def random_actions(space: Box, n: int, steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (steps, n, *space.shape)).astype(np.float32)


def assert_same(actual, desired, msg: str = "") -> None:
    """Equal: exactly for bools and ints, to the last bits for floats (see the module doc)."""
    actual, desired = np.asarray(actual), np.asarray(desired)
    assert actual.shape == desired.shape, msg
    if actual.dtype.kind == "f" or desired.dtype.kind == "f":
        low = np.float32 in (actual.dtype, desired.dtype)
        rtol, atol = (1e-6, 1e-6) if low else (1e-12, 1e-15)
        np.testing.assert_allclose(actual, desired, rtol=rtol, atol=atol, err_msg=msg)
    else:
        np.testing.assert_array_equal(actual, desired, err_msg=msg)


def assert_same_vector_info(info: dict, ref: dict, msg: str) -> None:
    """Gymnasium's vector info: the same keys, masks, and values where the masks are set."""
    assert info.keys() == ref.keys(), f"{msg}: {sorted(info)} != {sorted(ref)}"
    for key in (k for k in ref if not k.startswith("_")):
        mask = ref[f"_{key}"]
        np.testing.assert_array_equal(info[f"_{key}"], mask, err_msg=f"{msg}: _{key}")
        assert_same(info[key][mask], ref[key][mask], f"{msg}: {key}")


def assert_info_equal(vector_info: dict, single_info: dict, i: int) -> None:
    for key, value in single_info.items():
        assert vector_info[f"_{key}"][i], key
        assert_same(vector_info[key][i], value, key)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("driver", ["random", "heuristic"])
def test_vector_env_equals_single_envs_across_next_step_autoresets(scheme, driver):
    """Random forces: every episode hits the 25-step limit together. The heuristic: episodes
    reach the goal at different steps (about 80 to 130; Traditional, acting on raw noisy
    readings, up to about 300 under the default's drag), so live and restarting episodes mix."""
    limit, steps = (25, STEPS) if driver == "random" else (400, 500)
    overrides = {"plant.max_episode_steps": limit}
    venv = TwinVectorEnv(N, scheme, overrides=overrides)
    singles = [TwinEnv(scheme, overrides=overrides) for _ in range(N)]
    controller = EnergyPumpingController(scheme, venv.config)
    obs, _ = venv.reset(seed=SEED)
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=SEED + i)
        np.testing.assert_array_equal(obs[i], o)
    noise = random_actions(venv.single_action_space, N, steps, seed=1)
    needs_reset = np.zeros(N, dtype=bool)
    autoresets, goals, mixed = 0, 0, False
    for t in range(steps):
        mixed |= 0 < needs_reset.sum() < N
        action = noise[t] if driver == "random" else controller.act(obs) + 0.3 * noise[t]
        obs, reward, terminated, truncated, info = venv.step(action)
        assert obs.dtype == np.float32 and obs.shape == (N, *venv.single_observation_space.shape)
        for i, env in enumerate(singles):
            if needs_reset[i]:
                o, _ = env.reset()
                r, te, tr = 0.0, False, False
                autoresets += 1
                assert not info.get("_selected", np.zeros(N, dtype=bool))[i]
            else:
                o, r, te, tr, inf = env.step(action[i])
                assert_info_equal(info, inf, i)
            assert_same(obs[i], o, f"step {t} env {i}")
            assert_same(reward[i], r, f"step {t} env {i}")
            assert (terminated[i], truncated[i]) == (te, tr)
        goals += int(terminated.sum())
        needs_reset = terminated | truncated
    if driver == "random":
        assert autoresets >= N * (steps // (limit + 1))
    else:
        assert goals >= N and mixed


@pytest.mark.parametrize("plant", ["mountain_car", "pendulum"])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_vector_env_equals_gymnasium_sync_vector_env(scheme, plant):
    """Gymnasium's own next-step autoreset over single envs is the reference, for each plant
    (Pendulum: an angle in the observation, no goal, a 2 N m torque bound)."""
    venv = TwinVectorEnv(N, scheme, overrides=SHORT, plant=plant)
    ref = SyncVectorEnv([partial(TwinEnv, scheme, overrides=SHORT, plant=plant)] * N)
    assert venv.config.plant.name == plant
    assert venv.single_observation_space == ref.single_observation_space
    assert venv.single_action_space == ref.single_action_space
    assert venv.observation_space == ref.observation_space
    assert venv.action_space == ref.action_space
    obs, info = venv.reset(seed=SEED)
    ref_obs, ref_info = ref.reset(seed=SEED)
    np.testing.assert_array_equal(obs, ref_obs)
    assert_same_vector_info(info, ref_info, "reset")
    actions = random_actions(venv.single_action_space, N, STEPS, seed=2)
    for t in range(STEPS):
        got, want = venv.step(actions[t]), ref.step(actions[t])
        for a, b in zip(got[:4], want[:4], strict=True):
            assert_same(a, b, f"step {t}")
        assert_same_vector_info(got[4], want[4], f"step {t}")


def test_vector_env_seed_list_and_spaces():
    seeds = [5, 17, 3]
    venv = TwinVectorEnv(3, "reverb")
    single = TwinEnv("reverb")
    assert venv.observation_space == batch_space(single.observation_space, 3)
    assert venv.action_space == batch_space(single.action_space, 3)
    assert venv.observation_space.shape == (3, 4) and venv.action_space.shape == (3, 3)
    obs, _ = venv.reset(seed=seeds)
    assert obs.dtype == np.float32 and venv.observation_space.contains(obs)
    actions = random_actions(single.action_space, 3, 10, seed=3)
    for t in range(10):
        obs, reward, *_ = venv.step(actions[t])
        assert venv.observation_space.contains(obs)
    for i, s in enumerate(seeds):
        single.reset(seed=s)
        for t in range(10):
            o, r, *_ = single.step(actions[t, i])
        assert_same(obs[i], o)
        assert_same(reward[i], r)
    with pytest.raises(ValueError, match="2 seeds for 3 environments"):
        venv.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="num_envs"):
        TwinVectorEnv(0, "reverb")
    with pytest.raises(ValueError, match="unknown"):
        TwinVectorEnv(2, "nope")


def test_vector_env_same_seed_same_batch_different_seed_different():
    def run(seed):
        venv = TwinVectorEnv(3, "cost", overrides=SHORT)
        obs = [venv.reset(seed=seed)[0]]
        for a in random_actions(venv.single_action_space, 3, 30, seed=0):
            obs.append(venv.step(a)[0])
        return np.array(obs)

    np.testing.assert_array_equal(run(9), run(9))
    assert not np.array_equal(run(9), run(10))


def sb3_rollout(venv, actions: np.ndarray, seed: int) -> list:
    venv.seed(seed)
    out = [venv.reset()]
    for a in actions:
        out.append(venv.step(a))
    return out


@pytest.mark.parametrize("scheme", SCHEMES)
def test_sb3_adapter_equals_dummy_vec_env_of_monitored_single_envs(scheme):
    native = TwinVecEnv(N, scheme, overrides=SHORT)
    ref = DummyVecEnv([lambda: Monitor(TwinEnv(scheme, overrides=SHORT))] * N)
    assert native.num_envs == ref.num_envs
    assert native.observation_space == ref.observation_space
    assert native.action_space == ref.action_space
    actions = random_actions(native.action_space, N, STEPS, seed=4)
    got, want = sb3_rollout(native, actions, SEED), sb3_rollout(ref, actions, SEED)
    assert_same(got[0], want[0])
    assert got[0].dtype == np.float32
    episodes = 0
    for t, ((obs, rew, done, infos), (r_obs, r_rew, r_done, r_infos)) in enumerate(
        zip(got[1:], want[1:], strict=True)
    ):
        assert_same(obs, r_obs, f"step {t}")
        assert_same(rew, r_rew, f"step {t}")
        np.testing.assert_array_equal(done, r_done, err_msg=f"step {t}")
        assert obs.dtype == np.float32 and rew.dtype == np.float32 and done.dtype == bool
        for i in range(N):
            assert ("terminal_observation" in infos[i]) == bool(done[i])
            if not done[i]:
                continue
            episodes += 1
            assert_same(infos[i]["terminal_observation"], r_infos[i]["terminal_observation"])
            assert infos[i]["TimeLimit.truncated"] == r_infos[i]["TimeLimit.truncated"]
            assert infos[i]["episode"]["l"] == r_infos[i]["episode"]["l"]
            assert infos[i]["episode"]["r"] == pytest.approx(r_infos[i]["episode"]["r"], abs=1e-5)
    assert episodes >= N * (STEPS // 25)


def test_sb3_adapter_same_step_autoreset_against_single_envs():
    """Done envs return the reset obs now; the terminal obs is in the info."""
    scheme = "reverb"
    native = TwinVecEnv(N, scheme, overrides=SHORT)
    singles = [TwinEnv(scheme, overrides=SHORT) for _ in range(N)]
    native.seed(SEED)
    obs = native.reset()
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=SEED + i)[0])
    for a in random_actions(native.action_space, N, 60, seed=6):
        obs, rew, done, infos = native.step(a)
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(a[i])
            assert_same(rew[i], np.float32(r))
            assert done[i] == (te or tr)
            if te or tr:
                assert_same(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] == (tr and not te)
                o, _ = env.reset()
            assert_same(obs[i], o)


def test_sb3_adapter_reseeding_and_attribute_access():
    native = TwinVecEnv(2, "perfect")
    native.seed(1)
    first = native.reset()
    native.step(np.ones((2, 1), dtype=np.float32))
    native.seed(1)
    np.testing.assert_array_equal(native.reset(), first)
    native.seed(2)
    assert not np.array_equal(native.reset(), first)
    assert native.get_attr("scheme") == ["perfect", "perfect"]
    assert native.env_is_wrapped(Monitor) == [False, False]
