"""Fuzz the command line: random argv, random files as --config and --policy. Every run must
exit 0 or 2 with no traceback; anything else reaching the user is a bug.

Commands are drawn with small budgets (few runs, episodes and timesteps) so that the runs that
do get through stay fast; the values around them are random and mostly hostile.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reverb_twin import cli

FIELDS = [
    "twin.max_sensors",
    "twin.dt_requirement",
    "channel.rician_factor_db",
    "channel.path_loss_exponent",
    "channel.power_method",
    "plant.max_episode_steps",
    "network.sensors_per_feature",
    "agent.kappa",
    "ppo.n_steps",
    "ppo.use_sde",
    "nosuch.field",
    "twin",
]

WORDS = st.sampled_from(
    ["0", "-1", "1", "2", "3", "1e308", "nan", "inf", "", "x", "true", "[1, 2]", "{a=1}", "'s'"]
)
SCHEME = st.sampled_from(["reverb", "perfect", "error", "cost", "traditional", "all", "nope", ""])


@st.composite
def overrides(draw) -> list[str]:
    out = []
    for _ in range(draw(st.integers(0, 2))):
        out += ["--set", f"{draw(st.sampled_from(FIELDS))}={draw(WORDS)}"]
    return out


def _file_bytes() -> st.SearchStrategy[bytes]:
    """Random files: bytes, text, TOML-ish, JSON, zips with random members."""
    zips = st.lists(
        st.tuples(
            st.sampled_from(["meta.json", "normalization.npz", "weights.npz", "x"]),
            st.binary(max_size=64),
        ),
        max_size=3,
    ).map(_zip)
    toml = st.lists(st.tuples(st.sampled_from(FIELDS), WORDS), max_size=3).map(
        lambda kv: "\n".join(
            f"[{k.partition('.')[0]}]\n{k.partition('.')[2] or 'a'} = {v or 0}" for k, v in kv
        ).encode()
    )
    return st.one_of(
        st.binary(max_size=200),
        toml,
        zips,
        st.just(b""),
        st.just(json.dumps({"format_version": 2}).encode()),
    )


def _zip(members) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in members:
            archive.writestr(name, data)
    return buffer.getvalue()


@st.composite
def argv(draw, folder: Path) -> list[str]:
    command = draw(st.sampled_from(["reproduce", "plot", "train", "evaluate", "power", "config"]))
    args = [command]
    config = folder / "config.toml"
    policy = folder / "policy.zip"
    if draw(st.booleans()):
        config.write_bytes(draw(_file_bytes()))
        args += ["--config", str(config)]
    if command == "reproduce":
        args += ["--runs", draw(st.sampled_from(["2", "0", "-3", "x"])), "--heuristic"]
        args += ["--schemes", draw(SCHEME), "--out", str(folder / "out"), "--quiet"]
        if draw(st.booleans()):
            args.append("--resume")
    elif command == "plot":
        args.append(str(draw(st.sampled_from([folder / "out", folder, folder / "none", config]))))
    elif command == "train":
        args += ["--scheme", draw(SCHEME), "--timesteps", draw(st.sampled_from(["1", "0"]))]
        args += ["--out", str(folder / "train"), "--eval-episodes", "1", "--quiet"]
        args += ["--set", "ppo.n_envs=2", "--set", "ppo.n_steps=8", "--set", "ppo.batch_size=8"]
        args += ["--set", "ppo.n_epochs=1", "--set", "plant.max_episode_steps=20"]
    elif command == "evaluate":
        args += ["--scheme", draw(SCHEME), "--episodes", draw(st.sampled_from(["1", "0"]))]
        args += ["--quiet", "--set", "plant.max_episode_steps=20"]
        kind = draw(st.sampled_from(["file", "heuristic", "empty", "missing"]))
        if kind == "file":
            policy.write_bytes(draw(_file_bytes()))
        where = {"file": str(policy), "heuristic": "heuristic", "empty": "", "missing": "/no/x"}
        args += ["--policy", where[kind]]
    elif command == "power":
        args += ["--distances", *draw(st.lists(WORDS, min_size=1, max_size=2))]
    return args + draw(overrides())


@pytest.mark.slow
@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_every_cli_run_exits_0_or_2_without_a_traceback(data, tmp_path_factory, capsys):
    folder = tmp_path_factory.mktemp("fuzz")
    args = data.draw(argv(folder))
    try:
        code = cli.main(args)
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    err = capsys.readouterr().err
    assert code in (0, 2), (args, code, err)
    assert "Traceback" not in err, (args, err)
    if code == 2 and not err.startswith("usage:"):
        assert err.startswith("reverb-twin: error: ") and err.count("\n") == 1, (args, err)
