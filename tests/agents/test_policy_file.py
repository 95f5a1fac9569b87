"""Policy files: the save/load round trip, the config compatibility check, and a clear
``PolicyError`` (never a zipfile, zlib, JSON or torch exception) for a bad or missing file,
a zip bomb, a lying header, odd members, and weights of the wrong key, shape, dtype or value."""

from __future__ import annotations

import dataclasses
import io
import itertools
import json
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from reverb_twin.agents import (
    PolicyError,
    TrainedPolicy,
    load_policy,
    policy_file,
    shipped_policy_path,
)
from reverb_twin.agents.ppo import actor_critic_of, make_model, policy_from_model
from reverb_twin.core.config.schema import Config
from reverb_twin.core.loading import load_config
from reverb_twin.core.schemes import PAPER_SCHEMES as SCHEMES
from reverb_twin.envs import TwinVecEnv


def make_policy(scheme: str, config: Config, seed: int = 0) -> TrainedPolicy:
    """An untrained but seeded PPO agent: its random weights still give varied actions."""
    venv = TwinVecEnv(2, scheme, config)
    _, model = make_model(venv, config, seed)
    rng = np.random.default_rng(seed)
    dim = venv.observation_space.shape[0]
    mean, var = rng.normal(0.0, 0.3, dim), rng.uniform(0.05, 2.0, dim)
    meta = {"seed": seed, "total_timesteps": 0}
    return policy_from_model(model.policy, scheme, config, mean, var, meta, 7.5, 1e-6)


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
    assert (loaded.clip_obs, loaded.epsilon) == (7.5, 1e-6)
    assert loaded.weights.keys() == policy.weights.keys()
    assert all(np.array_equal(policy.weights[k], loaded.weights[k]) for k in policy.weights)
    assert not list(path.parent.glob(".*.tmp"))  # the atomic write cleaned up


def test_normalization_matches_vecnormalize(saved, cfg):
    """The frozen transform is VecNormalize's, with the same statistics."""
    from stable_baselines3.common.vec_env import VecNormalize

    policy, _ = saved
    venv = VecNormalize(TwinVecEnv(2, "reverb", cfg), norm_reward=False)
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
    with pytest.raises(PolicyError, match=r"'[^']+' is a folder, not a policy file"):
        load_policy(tmp_path, cfg, "reverb")


def _rewrite(source: Path, target: Path, change, extra: dict[str, bytes] | None = None) -> Path:
    """Copy a policy zip member by member, letting ``change(name, data)`` edit or drop each, and
    append the ``extra`` members."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w") as dst:
        for name in src.namelist():
            data = change(name, src.read(name))
            if data is not None:
                dst.writestr(name, data)
        for name, data in (extra or {}).items():
            dst.writestr(name, data)
    return target


def _npz(**arrays: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _zip(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _weights(path: Path) -> dict[str, np.ndarray]:
    with zipfile.ZipFile(path) as archive:
        return dict(np.load(io.BytesIO(archive.read("weights.npz")), allow_pickle=False))


def _npy_header_only(shape: tuple[int, ...]) -> bytes:
    """A .npy whose header promises ``shape`` float32 values and holds none of them."""
    buffer = io.BytesIO()
    header = {"descr": "<f4", "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(buffer, header)
    return buffer.getvalue()


def _declare_size(data: bytes, member: str, size: int) -> bytes:
    """A zip whose central directory and local header claim ``member`` unpacks to ``size``."""
    out = bytearray(data)
    for signature, name_at, size_at in ((b"PK\x01\x02", 28, 24), (b"PK\x03\x04", 26, 22)):
        start = out.find(signature)
        while start != -1:
            length = int.from_bytes(out[start + name_at : start + name_at + 2], "little")
            name_start = start + (46 if signature == b"PK\x01\x02" else 30)
            if out[name_start : name_start + length].decode() == member:
                out[start + size_at : start + size_at + 4] = size.to_bytes(4, "little")
            start = out.find(signature, start + 4)
    return bytes(out)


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
    put("a declared size over the cap", _declare_size(data, "weights.npz", 2**31))
    put("a lying header: smaller than the data", _declare_size(data, "weights.npz", 1000))
    with zipfile.ZipFile(path) as archive:
        size = archive.getinfo("weights.npz").file_size
    put("a lying header: larger than the data", _declare_size(data, "weights.npz", size + 99))
    with zipfile.ZipFile(path) as archive:
        meta = json.loads(archive.read("meta.json"))
    weights = _weights(path)
    key = "mlp_extractor.policy_net.0.weight"

    def member(name: str, target: str, payload, extra: dict[str, bytes] | None = None) -> None:
        out[name] = _rewrite(
            path, tmp / f"{name}.zip", lambda n, d: payload if n == target else d, extra
        )

    def meta_member(name: str, **changes) -> None:
        member(name, "meta.json", json.dumps(dict(meta, **changes)))

    def weights_member(name: str, **changes: np.ndarray | None) -> None:
        arrays = {k: v for k, v in (weights | changes).items() if v is not None}
        member(name, "weights.npz", _npz(**arrays))

    member("no meta.json", "meta.json", None)
    member("no weights", "weights.npz", None)
    member("no normalization", "normalization.npz", None)
    member("meta not json", "meta.json", b"{not json")
    member("meta a list", "meta.json", b"[1, 2]")
    member("meta nested too deeply", "meta.json", b"[" * 200_000)
    member("meta not utf-8", "meta.json", b"\xff\xfe{}")
    member(
        "meta without config", "meta.json", json.dumps({"format_version": 2, "scheme": "reverb"})
    )
    meta_member("meta bad config", config={"twin": {"max_sensors": 0}})
    meta_member("meta odd config", config={"network": {"sensors": 5}})
    meta_member("meta config a list", config=[1])
    meta_member("future format", format_version=99)
    meta_member("format as a string", format_version="2")
    member("meta without scheme", "meta.json", json.dumps({"format_version": 2, "config": {}}))
    meta_member("meta odd scheme", scheme=["reverb"])
    meta_member("meta without policy", policy=None)
    meta_member("net_arch a number", policy=dict(meta["policy"], net_arch=64))
    meta_member("net_arch zero width", policy=dict(meta["policy"], net_arch=[0]))
    meta_member("net_arch booleans", policy=dict(meta["policy"], net_arch=[True, True]))
    meta_member("net_arch odd dict", policy=dict(meta["policy"], net_arch={"pi": [64]}))
    meta_member("net_arch huge", policy=dict(meta["policy"], net_arch=[100_000, 100_000]))
    meta_member("net_arch other widths", policy=dict(meta["policy"], net_arch=[32, 32]))
    meta_member("use_sde a string", policy=dict(meta["policy"], use_sde="yes"))
    meta_member("log_std_init nan", policy=dict(meta["policy"], log_std_init=float("nan")))
    meta_member("log_std_init 1e30", policy=dict(meta["policy"], log_std_init=1e30))
    meta_member("log_std_init -1e30", policy=dict(meta["policy"], log_std_init=-1e30))
    meta_member("log_std_init 45", policy=dict(meta["policy"], log_std_init=45))
    meta_member("log_std_init 10**400", policy=dict(meta["policy"], log_std_init=10**400))
    meta_member("clip_obs 10**400", clip_obs=10**400)
    meta_member("policy extra setting", policy=dict(meta["policy"], activation_fn="ReLU"))
    meta_member("clip_obs negative", clip_obs=-1.0)
    meta_member("clip_obs missing", clip_obs=None)
    meta_member("epsilon zero", epsilon=0)
    member("weights random bytes", "weights.npz", rng.bytes(3000))
    weights_member("weights without a key", **{key: None})
    weights_member("weights with an extra key", extra=np.zeros(3, np.float32))
    weights_member("weights transposed", **{key: weights[key].T.copy()})
    weights_member("weights float64", **{key: weights[key].astype(np.float64)})
    weights_member("weights integer", **{key: weights[key].astype(np.int32)})
    weights_member("weights nan", **{key: np.full_like(weights[key], np.nan)})
    weights_member("weights inf", log_std=np.full_like(weights["log_std"], np.inf))
    with zipfile.ZipFile(io.BytesIO(_npz(**weights))) as archive:
        inner = {name: archive.read(name) for name in archive.namelist()}
    inner[f"{key}.npy"] = _npy_header_only((10**12,))
    member("weights header promises 4 TB", "weights.npz", _zip(inner))
    member("weights nested name", "weights.npz", _zip({"log_std/x.npy": b""}))
    member("normalization random bytes", "normalization.npz", rng.bytes(500))
    member("normalization wrong size", "normalization.npz", _npz(mean=np.zeros(3), var=np.ones(3)))
    member(
        "normalization negative variance",
        "normalization.npz",
        _npz(mean=np.zeros(4), var=np.array([1.0, -1.0, 1.0, 1.0])),
    )
    member("normalization without var", "normalization.npz", _npz(mean=np.zeros(4)))
    member(
        "normalization nan mean",
        "normalization.npz",
        _npz(mean=np.full(4, np.nan), var=np.ones(4)),
    )
    member(
        "normalization integers",
        "normalization.npz",
        _npz(mean=np.zeros(4, np.int64), var=np.ones(4, np.int64)),
    )
    member("an unexpected member", "meta.json", json.dumps(meta), {"policy.pth": b"x"})
    member("a nested member", "meta.json", json.dumps(meta), {"sub/weights.npz": b"x"})
    member("a parent path", "meta.json", json.dumps(meta), {"../weights.npz": b"x"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about the duplicate name
        member("a duplicate member", "meta.json", json.dumps(meta), {"meta.json": b"{}"})
    bz2 = tmp / "bzip2.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bz2, "w", zipfile.ZIP_BZIP2) as dst:
        for name in src.namelist():
            dst.writestr(name, src.read(name))
    out["bzip2 members"] = bz2
    bomb = tmp / "bomb.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as dst:
        for name in src.namelist():
            dst.writestr(name, bytes(20 << 20) if name == "weights.npz" else src.read(name))
    out["zip bomb"] = bomb
    return out


@pytest.fixture(scope="module")
def corrupted(saved, tmp_path_factory) -> dict[str, Path]:
    return _corruptions(saved[1], tmp_path_factory.mktemp("corrupted"))


def test_corrupted_files_give_a_clear_policy_error(corrupted, cfg):
    problems = []
    # With the checks of a config and scheme, and without them (a bare load).
    for (name, bad), checks in itertools.product(corrupted.items(), ({"config": cfg}, {})):
        try:
            load_policy(bad, **checks)
        except PolicyError as err:
            message = str(err)
            if (
                str(bad) not in message
                or "\n" in message
                or not any(word in message for word in ("corrupted", "invalid", "version"))
            ):
                problems.append(f"{name}: unclear message {message!r}")
        except Exception as err:  # the point: nothing but PolicyError may escape
            problems.append(f"{name}: {type(err).__module__}.{type(err).__name__}: {err}")
        else:
            problems.append(f"{name}: loaded without an error")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    ("case", "says"),
    [
        ("zip bomb", r"compressed \d+x, over 100x"),
        ("a declared size over the cap", r"unpacks to 2147483648 bytes"),
        ("a lying header: smaller than the data", "Bad CRC-32"),
        ("a lying header: larger than the data", r"unpacks to other than the \d+ bytes its"),
        ("an unexpected member", "unexpected member 'policy.pth'"),
        ("a duplicate member", "holds 'meta.json' twice"),
        ("a nested member", "'sub/weights.npz', a path"),
        ("a parent path", "'../weights.npz', a path"),
        ("bzip2 members", "compression method 12"),
        ("weights without a key", "weights.npz has no array 'mlp_extractor.policy_net.0.weight'"),
        ("weights with an extra key", "weights.npz holds an unexpected array 'extra'"),
        ("weights transposed", r"weight 'mlp_extractor.policy_net.0.weight' is float32 \(4, 64\)"),
        ("weights float64", r"'mlp_extractor.policy_net.0.weight' is float64 \(64, 4\), the net"),
        ("weights integer", "holds an array of int32, not of floats"),
        ("weights nan", "weight 'mlp_extractor.policy_net.0.weight' is not finite"),
        ("weights inf", "weight 'log_std' is not finite"),
        ("weights header promises 4 TB", r"does not match its shape \(1000000000000,\)"),
        (
            "net_arch other widths",
            r"weight 'log_std' is float32 \(64, 3\), the network needs float32 \(32, 3\)",
        ),
        ("net_arch huge", "is too large"),
        ("use_sde a string", "use_sde 'yes' is not a boolean"),
        ("log_std_init 1e30", r"log_std_init 1e\+30 is outside \[-40, 40\]"),
        ("log_std_init -1e30", r"log_std_init -1e\+30 is outside \[-40, 40\]"),
        ("log_std_init 45", r"log_std_init 45 is outside \[-40, 40\]"),
        ("log_std_init 10**400", r"log_std_init 10{400} is not a number"),
        ("clip_obs 10**400", r"clip_obs 10{400} is not a positive number"),
        ("future format", "format version 99; this reverb-twin reads only version 2"),
        ("format as a string", "its meta.json has no format_version"),
    ],
)
def test_each_corruption_is_named(corrupted, case, says):
    with pytest.raises(PolicyError, match=says):
        load_policy(corrupted[case])


def test_a_lying_header_cannot_blow_memory(saved, tmp_path):
    """30 MB of zeros that deflate 1000x, declared as 1.5 MB (ratio 50, under the caps): the
    reader stops at the declared size and refuses the member; it never holds the 30 MB."""
    _, path = saved
    liar = io.BytesIO()
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(liar, "w", zipfile.ZIP_DEFLATED) as dst:
        for name in src.namelist():
            dst.writestr(name, bytes(30 << 20) if name == "weights.npz" else src.read(name))
    with zipfile.ZipFile(liar) as archive:
        compressed = archive.getinfo("weights.npz").compress_size
    bad = tmp_path / "liar.zip"
    bad.write_bytes(_declare_size(liar.getvalue(), "weights.npz", 50 * compressed))
    tracemalloc.start()
    try:
        with pytest.raises(PolicyError, match="corrupted"):
            load_policy(bad)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 10 << 20, f"peak {peak / 2**20:.1f} MiB"


def test_an_oversized_file_is_not_opened(saved, tmp_path, monkeypatch):
    _, path = saved
    monkeypatch.setattr(policy_file, "MAX_FILE_BYTES", path.stat().st_size - 1)
    with pytest.raises(PolicyError, match="is larger than"):
        load_policy(path)


def test_format_1_is_refused_with_its_version_and_a_hint_to_retrain(saved, cfg, tmp_path):
    """The old layout (SB3's model.zip inside) is refused from meta.json alone."""
    _, path = saved
    with zipfile.ZipFile(path) as archive:
        meta = json.loads(archive.read("meta.json"))
    old = tmp_path / "old.zip"
    with zipfile.ZipFile(old, "w") as archive:
        archive.writestr("model.zip", b"PK\x05\x06" + bytes(18))
        archive.writestr("normalization.npz", _npz(mean=np.zeros(4), var=np.ones(4)))
        archive.writestr("meta.json", json.dumps(dict(meta, format_version=1)))
    with pytest.raises(PolicyError) as err:
        load_policy(old, cfg, "reverb")
    assert "format version 1" in str(err.value) and "only version 2" in str(err.value)
    assert "Retrain it with `reverb-twin train --scheme reverb`" in str(err.value)


def test_a_network_that_would_not_rebuild_the_same_is_refused(cfg):
    """A ReLU network has the same weights' shapes as a Tanh one: its file would act wrong."""
    from stable_baselines3.common.policies import ActorCriticPolicy

    venv = TwinVecEnv(2, "cost", cfg)
    relu = ActorCriticPolicy(
        venv.observation_space, venv.action_space, lambda _: 1e-3, activation_fn=torch.nn.ReLU
    )
    with pytest.raises(ValueError, match="only Stable-Baselines3's MlpPolicy"):
        policy_from_model(relu, "cost", cfg, np.zeros(4), np.ones(4), {}, 10.0, 1e-8)


def test_save_refuses_weights_a_load_would_refuse(cfg, tmp_path):
    policy = make_policy("cost", cfg)
    weights = dict(policy.weights, action_net_bias=np.zeros(1, np.float32))
    with pytest.raises(ValueError, match="holds an unexpected array 'action_net_bias'"):
        dataclasses.replace(policy, weights=weights).save(tmp_path / "odd.zip")
    assert not (tmp_path / "odd.zip").exists()


def test_loading_leaves_the_callers_torch_random_stream_alone(saved):
    torch.manual_seed(7)
    expected = torch.rand(3)
    torch.manual_seed(7)
    load_policy(saved[1])
    assert torch.equal(torch.rand(3), expected)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_shipped_policies_load_under_the_default_config(scheme, cfg):
    path = shipped_policy_path(scheme)
    if not path.is_file():
        pytest.skip(f"no shipped policy for {scheme} at {path}")
    with zipfile.ZipFile(path) as archive:
        assert sorted(archive.namelist()) == sorted(policy_file.MEMBERS)
    policy = load_policy(path, cfg, scheme)
    assert policy.scheme == scheme and policy.meta["format_version"] == 2
    dim = 2 if scheme in ("perfect", "traditional") else 4
    action = policy.act(observations(8, dim))
    assert action.shape == (8, 3 if scheme == "reverb" else 1)
    assert np.all(np.abs(action) <= 1.0)


def test_act_is_sb3_predict_on_normalized_observations(saved):
    """Within float32's rounding of SB3's forward pass (tests/agents/test_numpy_actor.py)."""
    policy, _ = saved
    obs = observations()
    expected, _ = actor_critic_of(policy).predict(policy.normalize(obs), deterministic=True)
    np.testing.assert_allclose(policy.act(obs), np.clip(expected, -1, 1), rtol=0, atol=4e-6)


def test_shipped_seeds_lists_the_seed_files_sorted_and_the_lowest_is_the_shipped_path(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(policy_file, "SHIPPED_POLICIES", tmp_path)
    for name in ("seed10.zip", "seed2.zip", "seed02.zip", "seedx.zip", "notes.txt"):
        (tmp_path / "reverb" / name).parent.mkdir(exist_ok=True)
        (tmp_path / "reverb" / name).write_bytes(b"")
    (tmp_path / "pendulum" / "reverb").mkdir(parents=True)
    (tmp_path / "pendulum" / "reverb" / "seed3.zip").write_bytes(b"")
    assert policy_file.shipped_seeds("reverb") == [2, 10]
    assert shipped_policy_path("reverb") == tmp_path / "reverb" / "seed2.zip"
    assert policy_file.shipped_seeds("reverb", "pendulum") == [3]
    assert policy_file.shipped_seeds("cost") == []
    assert shipped_policy_path("cost") == tmp_path / "cost" / "seed0.zip"


def test_every_scheme_ships_seed_0_in_the_seed_layout():
    assert all(policy_file.shipped_seeds(s)[:1] == [0] for s in ("reverb", "perfect", "energy"))
    assert policy_file.shipped_seeds("reverb", "pendulum")[:1] == [0]
