"""Cases of issue 18's kinds that no earlier test named (issue 18: "cases you have never seen,
of the same kinds, hold as well"): another command's folder, invalid numbers into other public
functions, other failures of a user's code, other edited files. Each is a one-line refusal
naming the folder, file, field or scheme (exit 2 on the command line), never a traceback and
never a silent answer."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from reverb_twin.cli import main
from reverb_twin.core import schemes
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.plants import PLANTS
from reverb_twin.core.radio.sensors import network_from_config
from reverb_twin.core.scheduling import perfect_schedule
from reverb_twin.core.scheduling.energy import energy_schedule
from reverb_twin.core.scheduling.optimal import optimal_schedule
from reverb_twin.core.twin import DigitalTwin
from reverb_twin.core.world import Readings
from reverb_twin.envs.vector import episode_streams
from reverb_twin.results.lock import LOCK_FILE
from tiny_specs import SWEEP_SPEC, calibration_spec

CONFIG = load_config()
NETWORK = network_from_config(CONFIG).with_power(np.full(29, 1e-3))
M, D, K = NETWORK.H.shape


def _refused(capsys, *argv) -> str:
    """The one line of a refusal with exit code 2."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exit_:  # argparse's own errors
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith("reverb-twin"), err
    return line


# --- another command's folder, and edited files --------------------------------------------
@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    """A finished tiny folder of each study command, and its spec."""
    root = tmp_path_factory.mktemp("made")
    (root / "sweep.toml").write_text(SWEEP_SPEC, encoding="utf-8")
    (root / "calibrate.toml").write_text(calibration_spec(trials=1), encoding="utf-8")
    made = {}
    for command in ("sweep", "calibrate"):
        out = root / command
        argv = [command, root / f"{command}.toml", "--out", out, "--quiet", "--workers", "1"]
        assert main([str(a) for a in argv]) == 0
        made[command] = out
    return made


@pytest.fixture
def copies(folders, tmp_path) -> dict[str, Path]:
    return {c: Path(shutil.copytree(f, tmp_path / c)) for c, f in folders.items()}


def _files(folder: Path) -> dict[str, bytes]:
    """Every file but the lock (which a refused command may take), with its bytes."""
    files = (p for p in folder.rglob("*") if p.is_file() and p.name != LOCK_FILE)
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in files}


@pytest.mark.parametrize(
    ("command", "into"),
    [("sweep", "calibrate"), ("calibrate", "sweep"), ("reproduce", "sweep"),
     ("reproduce", "calibrate")],
)  # fmt: skip
def test_a_command_refuses_another_commands_folder(copies, folders, command, into, capsys):
    out = copies[into]
    before = _files(out)
    if command == "reproduce":
        argv = ["reproduce", "--heuristic", "--schemes", "error", "--runs", "2", "--quiet"]
    else:
        argv = [command, folders[command].parent / f"{command}.toml", "--quiet", "--workers", "1"]
    for flag in ([], ["--resume"], ["--force"]):
        line = _refused(capsys, *argv, "--out", out, *flag)
        assert f"{out} holds {into} results" in line, line
    assert _files(out) == before


def test_plot_refuses_a_calibration_folder_whose_report_was_edited(copies, capsys):
    out = copies["calibrate"]
    data = json.loads((out / "calibration.json").read_text())
    data["best"] = {"loss": -1.0}
    (out / "calibration.json").write_text(json.dumps(data))
    assert f"{out} holds calibrate results" in _refused(capsys, "plot", out)


def test_an_edited_field_of_sweep_json_is_refused_by_plot_and_resume(copies, folders, capsys):
    out = copies["sweep"]
    data = json.loads((out / "sweep.json").read_text())
    data["spec"]["runs"] = 5  # the point files hold 4 runs
    (out / "sweep.json").write_text(json.dumps(data))
    line = _refused(capsys, "plot", out)
    assert "sweep.json" in line or "point" in line, line
    spec = folders["sweep"].parent / "sweep.toml"
    line = _refused(capsys, "sweep", spec, "--out", out, "--resume", "--quiet", "--workers", "1")
    assert str(out) in line, line


def test_an_edited_calibration_manifest_is_refused_on_resume(copies, folders, capsys):
    out = copies["calibrate"]
    path = out / "calibration-manifest.json"
    data = json.loads(path.read_text())
    data["spec"]["runs"] = 3
    path.write_text(json.dumps(data))
    spec = folders["calibrate"].parent / "calibrate.toml"
    line = _refused(
        capsys, "calibrate", spec, "--out", out, "--resume", "--quiet", "--workers", "1"
    )
    assert "calibration-manifest.json" in line or str(out) in line, line


def test_calibrate_and_evaluate_refuse_runs_that_cannot_fit_within_seconds(tmp_path, capsys):
    # sweep and reproduce refused runs = 10**18 up front; these two hung building their tasks.
    spec = tmp_path / "calibrate.toml"
    spec.write_text(calibration_spec().replace("runs = 2", f"runs = {10**18}"), encoding="utf-8")
    line = _refused(capsys, "calibrate", spec, "--out", tmp_path / "out", "--quiet")
    assert f"{spec}: runs = {10**18} for the 1 evaluations of a trial" in line, line
    assert not (tmp_path / "out").exists()
    argv = ["evaluate", "--scheme", "error", "--policy", "heuristic", "--quiet"]
    line = _refused(capsys, *argv, "--episodes", 10**18)
    assert f"runs = {10**18} is out of range" in line and "more than this machine has" in line


# --- invalid numbers into other public functions --------------------------------------------
def _prior(b: int = 2) -> tuple[np.ndarray, np.ndarray]:
    return np.tile(np.diag([1e-2, 1e-4]), (b, 1, 1)), np.full((b, K), 1e-6)


@pytest.mark.parametrize("scheduler", [energy_schedule, optimal_schedule, perfect_schedule])
@pytest.mark.parametrize("flaw", ["nan prior", "negative variance", "asymmetric", "nan xi2"])
def test_the_other_schedulers_refuse_an_invalid_prior(scheduler, flaw):
    prior, xi2_bar = _prior()
    if flaw == "nan prior":
        prior[1, 0, 0] = np.nan
    elif flaw == "negative variance":
        prior[0, 1, 1] = -1.0
    elif flaw == "asymmetric":
        prior[0, 0, 1] = 1.0
    else:
        xi2_bar[0, 0] = np.nan
    with pytest.raises(ValueError):
        scheduler(prior, NETWORK, xi2_bar, 3, np.random.default_rng(0))


@pytest.mark.parametrize("power", [np.full(M, np.nan), np.full(M, -1.0), np.ones(M + 1)])
def test_a_network_refuses_an_invalid_power(power):
    with pytest.raises(ValueError, match="power"):
        NETWORK.with_power(power)


def test_a_belief_refuses_readings_of_the_wrong_shape():
    twin = DigitalTwin(CONFIG, "reverb", 2)
    twin.reset()
    observe = lambda mask, exact: Readings(np.zeros((2, M + 1, D)))  # noqa: E731
    with pytest.raises(ValueError, match=r"readings must have shape \(B, M, D\)"):
        twin.step(np.zeros(2), np.ones((2, K)), observe, np.random.default_rng(0))


def test_an_engine_refuses_streams_of_another_batch():
    engine = TwinEngine(CONFIG, "error", 3)
    streams = episode_streams(0, 3)
    engine.reset(np.arange(3), streams)
    with pytest.raises(ValueError, match="streams"):
        engine.step(np.zeros((3, engine.action_dim)), episode_streams(0, 2))


# --- other failures of a user's code ---------------------------------------------------------
@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """``write(name, code)`` puts a user's module on the path; what it registers is removed."""
    monkeypatch.syspath_prepend(str(tmp_path))
    before_plants, before_schemes = set(PLANTS), set(schemes.SCHEME_REGISTRY)
    written = []

    def write(name: str, code: str) -> str:
        (tmp_path / f"{name}.py").write_text(code, encoding="utf-8")
        written.append(name)
        return name

    yield write
    for name in written:
        sys.modules.pop(name, None)
    for name in set(PLANTS) - before_plants:
        del PLANTS[name]
    for name in set(schemes.SCHEME_REGISTRY) - before_schemes:
        del schemes.SCHEME_REGISTRY[name]


def test_a_plant_whose_factory_raises_is_one_line_naming_it(user_module, capsys):
    name = user_module(
        "broken_plant",
        "from reverb_twin.core.plants import PLANTS, MountainCar\n"
        "class Broken(MountainCar):\n"
        "    name = 'broken'\n"
        "    def __init__(self, *args, **kwargs):\n"
        "        raise RuntimeError('no such hill')\n"
        "PLANTS['broken'] = Broken\n",
    )
    line = _refused(
        capsys, "--import", name, "evaluate", "--scheme", "error", "--policy", "heuristic",
        "--episodes", "1", "--quiet", "--set", "plant.name=broken",
    )  # fmt: skip
    assert "broken" in line and "RuntimeError: no such hill" in line, line


SCHEDULES = {
    "a float mask": "Schedule(np.full((b, m), 0.0), np.full((b, 1), -1), np.zeros((b, 2, 2)))",
    "a mask of another width": "Schedule(np.zeros((b, m + 1), bool), np.full((b, 1), -1))",
    "no Schedule": "None",
    "an order of another shape": (
        "Schedule(np.zeros((b, m), bool), np.zeros((b + 1, 7), int), np.zeros((b, 2, 2)))"
    ),
    "an order naming an SA not scheduled": (
        "Schedule(np.zeros((b, m), bool), np.zeros((b, 1), int), np.zeros((b, 2, 2)))"
    ),
    "no posterior nor the means to compute it": (
        "Schedule(np.zeros((b, m), bool), np.full((b, 1), -1))"
    ),
}


@pytest.mark.parametrize("returns", SCHEDULES)
def test_a_scheduler_returning_a_wrong_schedule_is_one_line_naming_its_scheme(
    user_module, capsys, returns
):
    name = user_module(
        "wrong_schedule",
        "import numpy as np\n"
        "from reverb_twin.core.schemes import register_scheme\n"
        "from reverb_twin.core.scheduling import Schedule\n"
        "def wrong(prior_cov, network, xi2_bar, max_sensors, rng=None):\n"
        "    b, m = len(prior_cov), network.n_sensors\n"
        f"    return {SCHEDULES[returns]}\n"
        "register_scheme('wrong', wrong)\n",
    )
    line = _refused(
        capsys, "--import", name, "evaluate", "--scheme", "wrong", "--policy", "heuristic",
        "--episodes", "1", "--quiet", "--workers", "1",
    )  # fmt: skip
    assert "scheme 'wrong'" in line, line
