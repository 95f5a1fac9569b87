"""Policy files: the save/load round trip, the config compatibility check, and a clear
``PolicyError`` (never a zipfile, zlib, JSON or torch exception) for a bad or missing file."""

from __future__ import annotations

import io
import itertools
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO

from reverb_twin.agents import PolicyError, TrainedPolicy, load_policy, shipped_policy_path
from reverb_twin.config import SCHEMES, Config, load_config
from reverb_twin.envs import MountainCarTwinVecEnv


def make_policy(scheme: str, config: Config, seed: int = 0) -> TrainedPolicy:
    """An untrained but seeded PPO agent: its random weights still give varied actions."""
    venv = MountainCarTwinVecEnv(2, scheme, config)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, seed=seed, device="cpu")
    rng = np.random.default_rng(seed)
    dim = venv.observation_space.shape[0]
    return TrainedPolicy(
        scheme=scheme,
        model=model,
        obs_mean=rng.normal(0.0, 0.3, dim),
        obs_var=rng.uniform(0.05, 2.0, dim),
        config=config,
        meta={"seed": seed, "total_timesteps": 0},
    )


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


@pytest.fixture(scope="module")
def saved(cfg, tmp_path_factory) -> tuple[TrainedPolicy, Path]:
    policy = make_policy("reverb", cfg)
    return policy, policy.save(tmp_path_factory.mktemp("policy") / "reverb.zip")


def observations(n: int = 64, dim: int = 4) -> np.ndarray:
    return np.random.default_rng(3).uniform(-1.5, 1.5, (n, dim)).astype(np.float32)


def test_round_trip_gives_the_same_actions(saved, cfg):
    policy, path = saved
    loaded = load_policy(path, cfg, "reverb")
    obs = observations()
    expected = policy.act(obs)
    assert expected.shape == (64, 3) and np.ptp(expected, axis=0).min() > 0  # not constant
    np.testing.assert_array_equal(loaded.act(obs), expected)
    np.testing.assert_array_equal(loaded.obs_mean, policy.obs_mean)
    np.testing.assert_array_equal(loaded.obs_var, policy.obs_var)
    assert loaded.scheme == "reverb" and loaded.config == cfg
    assert loaded.meta["seed"] == 0
    assert not list(path.parent.glob(".*.tmp"))  # the atomic write cleaned up


def test_normalization_matches_vecnormalize(saved, cfg):
    """The frozen transform is VecNormalize's, with the same statistics."""
    from stable_baselines3.common.vec_env import VecNormalize

    policy, _ = saved
    venv = VecNormalize(MountainCarTwinVecEnv(2, "reverb", cfg), norm_reward=False)
    venv.obs_rms.mean, venv.obs_rms.var = policy.obs_mean, policy.obs_var
    obs = observations()
    np.testing.assert_allclose(policy.normalize(obs), venv.normalize_obs(obs), rtol=1e-6)


def test_a_policy_of_another_config_is_refused_naming_the_field(cfg, tmp_path):
    other = cfg.with_overrides({"twin.max_sensors": 5})
    path = make_policy("reverb", other).save(tmp_path / "reverb.zip")
    with pytest.raises(PolicyError, match=r"twin\.max_sensors: 5 -> 10"):
        load_policy(path, cfg, "reverb")
    assert load_policy(path, other, "reverb").config == other  # its own config is fine
    assert load_policy(path).config == other  # no config given: no check


def test_a_channel_or_ppo_only_difference_is_accepted(cfg, tmp_path):
    """The agent never sees watts, and PPO's settings only shaped the training."""
    other = cfg.with_overrides(
        {"channel.path_loss_exponent": 3.0, "channel.power_method": "azari", "ppo.n_envs": 2}
    )
    policy = make_policy("cost", other)
    path = policy.save(tmp_path / "cost.zip")
    loaded = load_policy(path, cfg, "cost")
    obs = observations(dim=4)
    np.testing.assert_array_equal(loaded.act(obs), policy.act(obs))


def test_a_scheme_mismatch_is_refused(saved, cfg):
    _, path = saved
    with pytest.raises(PolicyError, match="trained for scheme 'reverb', not 'cost'"):
        load_policy(path, cfg, "cost")


def test_a_missing_file(tmp_path, cfg):
    with pytest.raises(PolicyError, match="does not exist"):
        load_policy(tmp_path / "nope.zip", cfg, "reverb")
    with pytest.raises(PolicyError, match="does not exist"):
        load_policy(tmp_path, cfg, "reverb")  # a folder is not a policy file


def _rewrite(source: Path, target: Path, change) -> Path:
    """Copy a policy zip member by member, letting ``change(name, data)`` edit or drop each."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w") as dst:
        for name in src.namelist():
            data = change(name, src.read(name))
            if data is not None:
                dst.writestr(name, data)
    return target


def _corruptions(path: Path, tmp: Path) -> dict[str, Path]:
    data = path.read_bytes()
    rng = np.random.default_rng(0)
    out: dict[str, Path] = {}

    def put(name: str, payload: bytes) -> None:
        out[name] = tmp / f"{name}.zip"
        out[name].write_bytes(payload)

    put("random bytes", rng.bytes(5000))
    put("empty", b"")
    put("truncated", data[: len(data) // 2])
    put("truncated tail", data[:-30])
    flipped = bytearray(data)
    middle = slice(len(data) // 3, len(data) // 3 + 64)
    flipped[middle] = bytes(255 - b for b in flipped[middle])
    put("bytes flipped inside", bytes(flipped))
    meta = json.loads(zipfile.ZipFile(path).read("meta.json"))

    def member(name: str, target: str, payload) -> None:
        out[name] = _rewrite(path, tmp / f"{name}.zip", lambda n, d: payload if n == target else d)

    member("no meta.json", "meta.json", None)
    member("no model", "model.zip", None)
    member("no normalization", "normalization.npz", None)
    member("meta not json", "meta.json", b"{not json")
    member("meta a list", "meta.json", b"[1, 2]")
    member(
        "meta without config", "meta.json", json.dumps({"format_version": 1, "scheme": "reverb"})
    )
    member(
        "meta bad config", "meta.json", json.dumps(dict(meta, config={"twin": {"max_sensors": 0}}))
    )
    member(
        "meta odd config", "meta.json", json.dumps(dict(meta, config={"network": {"sensors": 5}}))
    )
    member("meta config a list", "meta.json", json.dumps(dict(meta, config=[1])))
    member("future format", "meta.json", json.dumps(dict(meta, format_version=99)))
    member("meta without scheme", "meta.json", json.dumps({"format_version": 1, "config": {}}))
    member("meta odd scheme", "meta.json", json.dumps(dict(meta, scheme=["reverb"])))
    member("model random bytes", "model.zip", rng.bytes(3000))
    model = zipfile.ZipFile(io.BytesIO(zipfile.ZipFile(path).read("model.zip")))
    damaged = io.BytesIO()
    with zipfile.ZipFile(damaged, "w") as archive:  # SB3's zip without its weights
        for name in model.namelist():
            if name != "policy.pth":
                archive.writestr(name, model.read(name))
    member("model without weights", "model.zip", damaged.getvalue())
    member("normalization random bytes", "normalization.npz", rng.bytes(500))
    bad_norm = io.BytesIO()
    np.savez(bad_norm, mean=np.zeros(3), var=np.ones(3))
    member("normalization wrong size", "normalization.npz", bad_norm.getvalue())
    negative = io.BytesIO()
    np.savez(negative, mean=np.zeros(4), var=np.array([1.0, -1.0, 1.0, 1.0]))
    member("normalization negative variance", "normalization.npz", negative.getvalue())
    only_mean = io.BytesIO()
    np.savez(only_mean, mean=np.zeros(4))
    member("normalization without var", "normalization.npz", only_mean.getvalue())
    return out


def test_corrupted_files_give_a_clear_policy_error(saved, cfg, tmp_path):
    _, path = saved
    problems = []
    cases = _corruptions(path, tmp_path)
    # With the checks of a config and scheme, and without them (a bare load).
    for (name, bad), checks in itertools.product(cases.items(), ({"config": cfg}, {})):
        try:
            load_policy(bad, **checks)
        except PolicyError as err:
            message = str(err)
            if str(bad) not in message or not any(
                word in message for word in ("corrupted", "damaged", "invalid", "version")
            ):
                problems.append(f"{name}: unclear message {message!r}")
        except Exception as err:  # the point: nothing but PolicyError may escape
            problems.append(f"{name}: {type(err).__module__}.{type(err).__name__}: {err}")
        else:
            problems.append(f"{name}: loaded without an error")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_shipped_policies_load_under_the_default_config(scheme, cfg):
    path = shipped_policy_path(scheme)
    if not path.is_file():
        pytest.skip(f"no shipped policy for {scheme} at {path}")
    policy = load_policy(path, cfg, scheme)
    assert policy.scheme == scheme
    dim = 2 if scheme in ("perfect", "traditional") else 4
    action = policy.act(observations(8, dim))
    assert action.shape == (8, 3 if scheme == "reverb" else 1)
    assert np.all(np.abs(action) <= 1.0)


def test_act_is_sb3_predict_on_normalized_observations_and_restores_torch_threads(saved):
    import torch

    policy, _ = saved
    obs = observations()
    threads = torch.get_num_threads()
    actions = policy.act(obs)
    assert torch.get_num_threads() == threads
    expected, _ = policy.model.predict(policy.normalize(obs), deterministic=True)
    np.testing.assert_allclose(actions, np.clip(expected, -1, 1), rtol=1e-6, atol=1e-7)
