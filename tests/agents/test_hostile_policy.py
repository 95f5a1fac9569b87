"""A hostile policy file: a pickle whose unpickling creates a sentinel file, hidden in every
member where a pickle could hide (SB3's ``model.zip`` with a ``":serialized:"`` entry and
``.pth`` files, the weights as a pickle or as an object array, the normalization as an object
array, extra members). No way of loading a policy runs it: ``evaluate --policy``, a resumed
results folder whose policy was swapped, ``reproduce --policy``, a checkpoint. Each gives a clear
one-line error instead, and the sentinel never appears. The payload does run when unpickled the
unsafe way (the sanity tests), so these tests can fail."""

from __future__ import annotations

import base64
import importlib
import io
import json
import pickle
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from conftest import PLAIN_TRAINING
from reverb_twin.agents import PolicyError, load_policy, shipped_policy_path
from reverb_twin.agents.ppo import train
from reverb_twin.cli import main
from reverb_twin.core.loading import load_config
from reverb_twin.results import storage
from reverb_twin.simulation import montecarlo

reproduce_module = importlib.import_module("reverb_twin.studies.reproduce")

TINY_PPO = {
    "ppo.total_timesteps": 256,
    "ppo.n_envs": 2,
    "ppo.n_steps": 64,
    "ppo.batch_size": 64,
    "ppo.n_epochs": 1,
    **PLAIN_TRAINING,
}


class Payload:
    """Unpickling this calls ``open(path, "w")``: the file appearing proves that code ran."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self) -> tuple[Callable[..., object], tuple[str, str]]:
        return open, (self.path, "w")


def _zip(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _object_npz(sentinel: Path, *names: str) -> bytes:
    """An .npz whose arrays are object arrays holding the payload (numpy pickles them)."""
    buffer = io.BytesIO()
    np.savez(buffer, **{name: np.array([Payload(sentinel)], dtype=object) for name in names})
    return buffer.getvalue()


def _sb3_model_zip(sentinel: Path) -> bytes:
    """What Stable-Baselines3 writes, with the payload where it unpickles: a ``data`` entry's
    ``":serialized:"`` value (cloudpickle, base64) and the torch ``.pth`` files."""
    serialized = base64.b64encode(pickle.dumps(Payload(sentinel))).decode()
    data = {
        "policy_class": {":type:": "<class 'abc.ABCMeta'>", ":serialized:": serialized},
        "observation_space": {
            ":type:": "<class 'gymnasium.spaces.box.Box'>",
            ":serialized:": serialized,
        },
    }
    return _zip(
        {
            "data": json.dumps(data).encode(),
            "policy.pth": pickle.dumps(Payload(sentinel)),
            "pytorch_variables.pth": pickle.dumps(Payload(sentinel)),
            "_stable_baselines3_version": b"2.9.2",
        }
    )


def hostile_files(valid: Path, folder: Path, sentinel: Path) -> dict[str, Path]:
    """Policy files built from the valid one at ``valid``, one per place a pickle could hide
    (the whole file included), and one with the payload in every member at once."""
    with zipfile.ZipFile(valid) as archive:
        good = {name: archive.read(name) for name in archive.namelist()}
        meta = json.loads(good["meta.json"])
    with zipfile.ZipFile(io.BytesIO(good["weights.npz"])) as weights:
        weight_names = [name.removesuffix(".npy") for name in weights.namelist()]
    pickled = pickle.dumps(Payload(sentinel))
    serialized = {":serialized:": base64.b64encode(pickled).decode()}
    model_zip = _sb3_model_zip(sentinel)
    old_meta = json.dumps(dict(meta, format_version=1)).encode()
    cases = {
        "format 1 with SB3's model.zip": {
            "meta.json": old_meta,
            "model.zip": model_zip,
            "normalization.npz": _object_npz(sentinel, "mean", "var"),
        },
        "format 2 plus SB3's model.zip": good | {"model.zip": model_zip},
        "weights as a pickle": good | {"weights.npz": pickled},
        "weights with an object array": good
        | {"weights.npz": _object_npz(sentinel, *weight_names)},
        "normalization with an object array": good
        | {"normalization.npz": _object_npz(sentinel, "mean", "var")},
        "a policy.pth beside": good | {"policy.pth": pickled},
        "meta.json with serialized entries": good
        | {"meta.json": json.dumps(dict(meta, policy=serialized, clip_obs=serialized)).encode()},
        "everywhere at once": {
            "meta.json": json.dumps(dict(meta, policy=serialized)).encode(),
            "weights.npz": _object_npz(sentinel, *weight_names),
            "normalization.npz": _object_npz(sentinel, "mean", "var"),
            "model.zip": model_zip,
            "policy.pth": pickled,
            "data.pkl": pickled,
        },
    }
    paths = {"the file itself a pickle": folder / "hostile-pickle.zip"}
    paths["the file itself a pickle"].write_bytes(pickled)
    for i, (name, members) in enumerate(cases.items()):
        paths[name] = folder / f"hostile-{i}.zip"
        paths[name].write_bytes(_zip(members))
    return paths


CASES = [
    "the file itself a pickle",
    "format 1 with SB3's model.zip",
    "format 2 plus SB3's model.zip",
    "weights as a pickle",
    "weights with an object array",
    "normalization with an object array",
    "a policy.pth beside",
    "meta.json with serialized entries",
    "everywhere at once",
]


@pytest.fixture
def sentinel(tmp_path) -> Path:
    path = tmp_path / "SENTINEL"
    yield path
    assert not path.exists(), "the payload ran"


@pytest.fixture
def hostile(tmp_path, sentinel) -> dict[str, Path]:
    return hostile_files(shipped_policy_path("reverb"), tmp_path, sentinel)


# --- the payload is real ------------------------------------------------------------------------
def test_the_payload_runs_when_unpickled(tmp_path):
    sentinel = tmp_path / "SENTINEL"
    pickle.loads(pickle.dumps(Payload(sentinel)))
    assert sentinel.exists()


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_the_payload_runs_through_sb3s_loader_of_model_zip(tmp_path):
    """The path ``PPO.load`` took in format 1: the ``":serialized:"`` entry is unpickled."""
    from stable_baselines3.common.save_util import load_from_zip_file

    sentinel = tmp_path / "SENTINEL"
    try:
        load_from_zip_file(io.BytesIO(_sb3_model_zip(sentinel)), device="cpu")
    except Exception:  # what SB3 does after unpickling does not matter here
        pass
    assert sentinel.exists()


def test_the_payload_runs_when_an_npz_is_loaded_with_pickle_allowed(tmp_path):
    np.load(io.BytesIO(_object_npz(tmp_path / "npz", "mean")), allow_pickle=True)["mean"]
    assert (tmp_path / "npz").exists()
    np.load(io.BytesIO(pickle.dumps(Payload(tmp_path / "pickle"))), allow_pickle=True)
    assert (tmp_path / "pickle").exists()


# --- no way of loading runs it ------------------------------------------------------------------
@pytest.mark.parametrize("case", CASES)
def test_load_policy_refuses_it_without_running_it(hostile, case):
    with pytest.raises(PolicyError) as err:
        load_policy(hostile[case], load_config(), "reverb")
    message = str(err.value)
    assert str(hostile[case]) in message and "\n" not in message


@pytest.fixture
def no_unpickling(monkeypatch):
    """Every unpickler a policy could reach raises: loading must not need any of them."""
    import cloudpickle
    import torch
    from stable_baselines3 import PPO

    def forbidden(*args, **kwargs):
        raise AssertionError("an unpickler was called")

    for owner, name in (
        (pickle, "load"),
        (pickle, "loads"),
        (pickle, "Unpickler"),
        (cloudpickle, "load"),
        (cloudpickle, "loads"),
        (torch, "load"),
        (PPO, "load"),
    ):
        monkeypatch.setattr(owner, name, forbidden)


@pytest.mark.parametrize("case", CASES)
def test_no_unpickler_is_reached_even_by_a_hostile_file(hostile, case, no_unpickling):
    with pytest.raises(PolicyError):
        load_policy(hostile[case])


def test_a_valid_policy_loads_and_acts_without_any_unpickler(no_unpickling):
    policy = load_policy(shipped_policy_path("reverb"), load_config(), "reverb")
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 4)).astype(np.float32)
    assert policy.act(obs).shape == (5, 3)


@pytest.mark.parametrize("case", CASES)
def test_cli_evaluate_exits_2_with_one_line(hostile, case, capsys):
    argv = ["evaluate", "--scheme", "reverb", "--policy", str(hostile[case]), "--episodes", "1"]
    assert main([*argv, "--quiet"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("reverb-twin: error: policy file ")


@pytest.mark.slow
def test_cli_evaluate_in_a_fresh_process(hostile, tmp_path):
    argv = [sys.executable, "-m", "reverb_twin.cli", "evaluate", "--scheme", "reverb"]
    argv += ["--policy", str(hostile["everywhere at once"]), "--episodes", "1"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "reverb-twin: error: policy file" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.slow
def test_a_checkpoint_swapped_for_a_hostile_file(tmp_path, sentinel, capsys):
    config = load_config(overrides=TINY_PPO)
    train(
        "reverb",
        config,
        total_timesteps=256,
        out_dir=tmp_path,
        checkpoint_every=128,
        progress=False,
    )
    checkpoint = tmp_path / "reverb-checkpoint.zip"
    assert load_policy(checkpoint, config, "reverb").meta["total_timesteps"] == 256
    files = hostile_files(checkpoint, tmp_path, sentinel)
    for case in CASES:
        checkpoint.write_bytes(files[case].read_bytes())
        with pytest.raises(PolicyError):
            load_policy(checkpoint, config, "reverb")
        assert main(["evaluate", "--scheme", "reverb", "--policy", str(checkpoint), "--quiet"]) == 2
    assert capsys.readouterr().err.count("\n") == len(CASES)


# --- a results folder -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def interrupted_once(tmp_path_factory) -> tuple[Path, dict]:
    """A ``reproduce --train`` folder killed while evaluating reverb: perfect is complete, and
    reverb's policy is trained, saved and recorded, but its runs are not written."""
    real = montecarlo.run_chunk

    def killed_at_reverb(task):  # in this process, the chunks run scheme by scheme
        if task.scheme == "reverb":
            raise KeyboardInterrupt
        return real(task)

    out = tmp_path_factory.mktemp("interrupted") / "results"
    kwargs = {
        "runs": 2,
        "schemes": ("perfect", "reverb"),
        "controller": "train",
        "train_seeds": (0,),
        "config": load_config(overrides=TINY_PPO),
        "progress": False,
        "log": lambda line: None,
    }
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(montecarlo, "run_chunk", killed_at_reverb)
        with pytest.raises(KeyboardInterrupt):
            reproduce_module.reproduce(out, **kwargs)
    assert (out / "policies" / "reverb" / "seed0.zip").is_file()
    return out, kwargs


@pytest.fixture
def interrupted(interrupted_once, tmp_path) -> tuple[Path, dict]:
    """A copy of the interrupted folder, for one test to damage."""
    folder, kwargs = interrupted_once
    return Path(shutil.copytree(folder, tmp_path / "results")), kwargs


@pytest.mark.slow
def test_a_resumed_folder_with_a_swapped_policy_retrains_it(interrupted, hostile):
    out, kwargs = interrupted
    policy = out / "policies" / "reverb" / "seed0.zip"
    policy.write_bytes(hostile["everywhere at once"].read_bytes())
    lines: list[str] = []
    reproduce_module.reproduce(out, **(kwargs | {"log": lines.append}), resume=True)
    assert any(line.startswith("retraining reverb") for line in lines), lines
    assert load_policy(policy).scheme == "reverb"  # a valid policy again


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_a_resumed_folder_whose_manifest_vouches_for_the_swap_is_refused(
    interrupted, hostile, case
):
    """An attacker who can swap the policy can also rewrite its sha256 in the manifest: then
    the loader itself must refuse the file."""
    out, kwargs = interrupted
    policy = out / "policies" / "reverb" / "seed0.zip"
    policy.write_bytes(hostile[case].read_bytes())
    manifest = storage.read_manifest(out)
    manifest["trained_policies"]["reverb/seed0.zip"] = storage.sha256_file(policy)
    storage.write_manifest(out, manifest)
    with pytest.raises(PolicyError, match=str(policy)):
        reproduce_module.reproduce(out, **kwargs, resume=True)


def test_reproduce_with_a_hostile_policy_file(hostile, tmp_path):
    with pytest.raises(PolicyError):
        reproduce_module.reproduce(
            tmp_path / "results",
            runs=2,
            schemes=("reverb",),
            policy_files={"reverb": hostile["everywhere at once"]},
            progress=False,
            log=lambda line: None,
        )
    assert not (tmp_path / "results").exists()  # refused before any work
