"""Sweep specs: how points are built, and that every bad spec is refused before any work, with
a one-line error naming the spec file and the field (exit code 2 on the command line)."""

from __future__ import annotations

import numpy as np
import pytest

from reverb_twin.cli import main
from reverb_twin.core.loading import load_config
from reverb_twin.studies.sweep import SpecError, load_spec, run_sweep

VALID = 'schemes = ["reverb", "error"]\n'


def write(tmp_path, text: str, name: str = "spec.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_grid_is_crossed_in_order_then_explicit_points_are_appended(tmp_path):
    spec = load_spec(
        write(
            tmp_path,
            VALID
            + """
[set]
"plant.max_episode_steps" = 30
[grid]
"channel.path_loss_exponent" = [2.0, 3.0]
twin.max_sensors = [2, 5, 7]          # unquoted: TOML reads a nested table
[[points]]
"network.noise_scale" = 2.0
""",
        )
    )
    assert [p.id for p in spec.points] == list(range(7))
    assert [p.overrides for p in spec.points[:3]] == [
        {"channel.path_loss_exponent": 2.0, "twin.max_sensors": c} for c in (2, 5, 7)
    ]
    assert spec.points[6].overrides == {"network.noise_scale": 2.0}
    assert spec.fields == ["channel.path_loss_exponent", "twin.max_sensors", "network.noise_scale"]
    for point in spec.points:
        expected = load_config(overrides={"plant.max_episode_steps": 30, **point.overrides})
        assert point.config == expected
    values = spec.field_values()
    # A field a point does not set takes the point's config value (the default).
    assert values["twin.max_sensors"].tolist() == [2, 5, 7, 2, 5, 7, 10]
    assert values["twin.max_sensors"].dtype == np.int64
    assert values["network.noise_scale"].tolist() == [1.0] * 6 + [2.0]
    assert values["channel.path_loss_exponent"].dtype == np.float64


def test_defaults_one_point_and_seeds_ignored_without_training(tmp_path):
    spec = load_spec(write(tmp_path, VALID))
    assert len(spec.points) == 1 and spec.points[0].config == load_config()
    assert (spec.seeds, spec.runs, spec.eval_seed, spec.controller) == ((0,), 1000, 1000, "train")
    spec = load_spec(write(tmp_path, VALID + 'seeds = [3, 4]\ncontroller = "heuristic"\n'))
    assert spec.train_seeds == (0,)


def test_a_list_valued_field_is_json_text_and_base_files_layer(tmp_path):
    write(tmp_path, "[twin]\nmax_sensors = 4\n", "base.toml")
    spec = load_spec(
        write(
            tmp_path,
            VALID
            + 'base = "base.toml"\n[grid]\n"twin.dt_requirement" = [[1e-4, 1e-5], [1e-3, 1e-4]]\n',
        )
    )
    assert spec.points[0].config.twin.max_sensors == 4
    assert spec.field_values()["twin.dt_requirement"].tolist() == [
        "[0.0001, 1e-05]",
        "[0.001, 0.0001]",
    ]
    assert spec.resolved()["base"][0]["sha256"]


BAD_SPECS = [
    ("rnus = 5\n" + VALID, r"unknown key rnus; did you mean 'runs'\? Allowed keys: base, "),
    ("runs = 5\n", r"schemes is missing"),
    ("schemes = []\n", r"schemes is empty"),
    ('schemes = ["reverb", "nope"]\n', r"schemes\[1\] = 'nope' is unknown: allowed reverb"),
    ('schemes = ["reverb", "reverb"]\n', r"schemes names 'reverb' twice"),
    ('schemes = "reverb"\n', r"schemes must be a list of names"),
    (VALID + "runs = 0\n", r"runs = 0 is out of range: allowed \[1, inf\)"),
    (VALID + "runs = 2.5\n", r"runs must be an integer in \[1, inf\), got 2.5"),
    (VALID + "runs = true\n", r"runs must be an integer in \[1, inf\), got True"),
    (VALID + 'runs = "10"\n', r"runs must be an integer in \[1, inf\), got '10'"),
    (
        VALID + "eval_seed = -1\n",
        r"eval_seed = -1 is out of range: allowed \[0, 9223372036854775807\] \(numpy",
    ),
    (
        VALID + "seeds = [-1]\n",
        r"seeds\[0\] = -1 is out of range: allowed \[0, 4294967295\] \(Stable-Baselines3",
    ),
    (VALID + "seeds = [0, 4294967296]\n", r"seeds\[1\] = 4294967296 is out of range"),
    (VALID + "seeds = []\n", r"seeds is empty: give at least one"),
    (VALID + "seeds = 3\n", r"seeds must be a list of integers, got 3"),
    (VALID + "seeds = [1, 1]\n", r"seeds names 1 twice"),
    (VALID + 'controller = "magic"\n', r"controller = 'magic' is unknown: allowed train, heur"),
    (VALID + 'imports = ["no_such_module_xyz"]\n', r"imports no_such_module_xyz: cannot"),
    (VALID + "imports = [3]\n", r"imports must be a list of names"),
    (VALID + 'base = "missing.toml"\n', r"base: config file '.*missing.toml' does not exist"),
    (VALID + 'base = ["a.toml", ""]\n', r"base must be a config file name or a list"),
    (
        VALID + '[grid]\n"channel.path_loss_exponent" = 2.0\n',
        r"grid.channel.path_loss_exponent must be a non-empty list",
    ),
    (
        VALID + '[grid]\n"channel.path_loss_exponent" = []\n',
        r"grid.channel.path_loss_exponent must be a non-empty list",
    ),
    (VALID + "[grid]\nruns = [1, 2]\n", r"grid.runs must name a field as 'section.field'"),
    (
        VALID + '[grid]\n"channel.nope" = [1.0]\n',
        r"point 0 \(channel.nope = 1.0\): unknown field channel.nope",
    ),
    (
        VALID + '[grid]\n"chanel.path_loss_exponent" = [1.0]\n',
        r"point 0 \(chanel.path_loss_exponent = 1.0\): unknown field config.chanel; "
        r"did you mean 'channel'",
    ),
    (
        VALID + '[grid]\n"channel.path_loss_exponent" = [2.0, 99.0]\n',
        r"point 1 \(channel.path_loss_exponent = 99.0\): "
        r"channel.path_loss_exponent = 99.0 is out of range",
    ),
    (
        VALID + '[grid]\n"twin.max_sensors" = [2, 0]\n',
        r"point 1 \(twin.max_sensors = 0\): twin.max_sensors \(C\) = 0 is out of range",
    ),
    (
        VALID
        + '[grid]\n"channel.path_loss_exponent" = [2.0]\nchannel.path_loss_exponent = [3.0]\n',
        r"grid.channel.path_loss_exponent is given twice",
    ),
    (
        VALID + '[set]\n"ppo.n_envs" = 0\n',
        r"base and \[set\]: ppo.n_envs = 0 is out of range",
    ),
    (
        VALID + '[set]\n"twin.max_sensors" = 2\n[grid]\n"twin.max_sensors" = [3]\n',
        r"twin.max_sensors is both in \[set\] and in \[grid\]",
    ),
    (VALID + "points = [1]\n", r"points must be an array of tables"),
    (
        VALID + '[grid]\n"twin.max_sensors" = [2]\n[[points]]\n"network.noise_scale" = -1.0\n',
        r"point 1 \(points\[0\]: network.noise_scale = -1.0\): network.noise_scale",
    ),
    (
        VALID
        + "[grid]\n"
        + "".join(
            f'"{field}" = [{", ".join([value] * 30)}]\n'
            for field, value in (
                ("agent.kappa", "1e-6"),
                ("twin.max_sensors", "2"),
                ("ppo.gamma", "0.9"),
            )
        ),
        r"the spec has 27000 points: allowed at most 10000",
    ),
    (VALID + "[grid\n", r"is not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), BAD_SPECS)
def test_a_bad_spec_is_refused_naming_the_field(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(SpecError, match=message) as caught:
        load_spec(path)
    assert "\n" not in str(caught.value)
    assert str(path) in str(caught.value)


def test_a_missing_spec_file_is_named(tmp_path):
    with pytest.raises(SpecError, match=r"sweep spec '.*nope.toml' does not exist"):
        load_spec(tmp_path / "nope.toml")


def test_controllers_are_checked_for_every_point_before_any_work(tmp_path):
    out = tmp_path / "out"
    spec = write(tmp_path, 'schemes = ["all"]\ncontroller = "shipped"\n')
    with pytest.raises(
        SpecError, match=r"point 0 \(the base config\), controller = 'shipped': no policy for 'all'"
    ):
        run_sweep(spec, out)
    spec = write(tmp_path, VALID + 'controller = "shipped"\n[grid]\n"twin.max_sensors" = [10, 3]\n')
    with pytest.raises(
        SpecError,
        match=r"point 1 \(twin.max_sensors = 3\).*trained under another config.*"
        r"twin.max_sensors: 10 -> 3",
    ):
        run_sweep(spec, out)
    spec = write(tmp_path, VALID + 'controller = "heuristic"\n[set]\n"plant.name" = "pendulum"\n')
    with pytest.raises(SpecError, match=r"point 0 .*heuristic drives mountain_car"):
        run_sweep(spec, out)
    assert not out.exists()


def test_the_command_line_exits_2_with_the_message(tmp_path, capsys):
    spec = write(tmp_path, VALID + "runs = -3\n")
    code = main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip() == (
        f"reverb-twin: error: {spec}: runs = -3 is out of range: allowed [1, inf)"
    )
    assert not (tmp_path / "out").exists()


def test_policy_fingerprints_keep_what_the_agent_sees_of_the_channel():
    from reverb_twin.studies.sweep.cache import policy_fingerprint

    base = load_config()
    path_loss = load_config(overrides={"channel.path_loss_exponent": 3.5})
    limited = load_config(overrides={"channel.max_power_w": 10.0})
    for scheme in ("reverb", "error", "traditional"):  # the channel changes only the watts
        assert policy_fingerprint(base, scheme, 0) == policy_fingerprint(path_loss, scheme, 0)
        assert policy_fingerprint(base, scheme, 0) != policy_fingerprint(limited, scheme, 0)
    for scheme in ("optimal", "energy"):  # these choose by the powers themselves
        assert policy_fingerprint(base, scheme, 0) != policy_fingerprint(path_loss, scheme, 0)
    assert policy_fingerprint(base, "reverb", 0) != policy_fingerprint(base, "reverb", 1)
    assert policy_fingerprint(base, "reverb", 0) != policy_fingerprint(base, "optimal", 0)


def test_a_run_count_that_cannot_fit_is_refused_before_any_work(tmp_path, monkeypatch):
    from reverb_twin.studies.sweep import runner

    def started(*_args, **_kwargs):
        raise AssertionError("the sweep started work on runs = 10**18")

    monkeypatch.setattr(runner, "open_results", started)
    spec = write(tmp_path, VALID + f'controller = "heuristic"\nruns = {10**18}\n')
    with pytest.raises(
        ValueError, match=r"runs = 10+ needs about .* allowed up to about [\d,]+ runs"
    ):
        run_sweep(spec, tmp_path / "out", workers=1, progress=False, log=print)
    assert not (tmp_path / "out").exists()


def test_a_run_count_whose_points_cannot_fit_in_memory_is_refused_within_seconds(
    tmp_path, monkeypatch
):
    # As reproduce's check_memory refuses runs its machine cannot hold: a point's evaluations
    # (2 schemes x 1 seed x 10**6 runs) are held together until its file is written.
    from reverb_twin.simulation import montecarlo
    from reverb_twin.studies.sweep import runner

    def started(*_args, **_kwargs):
        raise AssertionError("the sweep started work on runs that cannot fit in memory")

    monkeypatch.setattr(runner, "open_results", started)
    monkeypatch.setattr(montecarlo, "_available_memory", lambda: 200 * 2**20)  # 200 MiB free
    spec = write(tmp_path, VALID + f'controller = "heuristic"\nruns = {10**6}\n')
    message = (
        rf"^{spec}: runs = 1000000 for the 2 evaluations of point 0: "
        r"runs = 2000000 is out of range: allowed up to about [\d,]+ runs .* more than this "
        r"machine has free"
    )
    with pytest.raises(SpecError, match=message):
        run_sweep(spec, tmp_path / "out", workers=1, progress=False, log=print)
    assert not (tmp_path / "out").exists()
