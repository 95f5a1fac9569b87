"""Configuration: the packaged paper set-up, overrides, and clear errors for bad values."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib

import numpy as np
import pytest
from scipy import stats

from conftest import LOW_NOISE
from reverb_twin.core import ekf
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.config.schema import (
    BANDWIDTH,
    DISTANCE,
    NOISE_POWER_DBM,
    NOISE_STD,
    OUTAGE_PROBABILITY,
    PATH_LOSS_EXPONENT,
    RICIAN_FACTOR_DB,
    SPECTRAL_EFFICIENCY,
    SYSTEM_GAIN,
    VARIANCE,
    ChannelConfig,
    Config,
)
from reverb_twin.core.loading import DEFAULT_PLANT, load_config, parse_override, plant_config_path
from reverb_twin.core.plants import make_plant
from reverb_twin.core.radio.channel import required_power, y_q_exact
from reverb_twin.core.radio.sensors import SensorNetwork, network_from_config
from reverb_twin.core.schemes import SCHEME_REGISTRY
from reverb_twin.core.validation import check_power


def test_packaged_paper_config_equals_the_defaults():
    assert plant_config_path(DEFAULT_PLANT).name == "paper.toml"
    assert plant_config_path(DEFAULT_PLANT).is_file()
    assert load_config() == load_config()


def test_with_overrides_returns_a_new_validated_config():
    base = load_config()
    changed = base.with_overrides({"twin.max_sensors": 5, "channel.outage_probability": 1e-3})
    assert changed is not base
    assert changed.twin.max_sensors == 5
    assert changed.channel.outage_probability == 1e-3
    assert base.twin.max_sensors == 10  # the original is untouched (frozen)
    assert changed.fingerprint(["plant"]) == base.fingerprint(["plant"])
    assert changed.fingerprint() != base.fingerprint()
    with pytest.raises(ConfigError, match=r"twin\.max_sensors"):
        base.with_overrides({"twin.max_sensors": -3})


def test_parse_override():
    assert parse_override("twin.max_sensors=5") == ("twin.max_sensors", 5)
    assert parse_override("channel.outage_probability=1e-3") == (
        "channel.outage_probability",
        1e-3,
    )
    assert parse_override("channel.power_method=azari") == ("channel.power_method", "azari")
    assert parse_override("twin.dt_requirement=[0.1, 0.2]") == (
        "twin.dt_requirement",
        [0.1, 0.2],
    )
    with pytest.raises(ConfigError, match=r"section\.field=value"):
        parse_override("max_sensors5")


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"twin.dt_requirement": [-0.01, 0.001]},
            r"dt_requirement\[0\].*allowed \[1e-100, 1e\+100\]",
        ),
        ({"twin.dt_requirement": [0.01, 0.0]}, r"twin\.dt_requirement\[1\].*allowed \[1e-100, "),
        (
            {"twin.initial_variance": [0.1, -1e-8]},
            r"twin\.initial_variance\[1\].*allowed \[0, 1e\+100\]",
        ),
        (
            {"plant.process_noise_cov": [[1e-6, 1e-7], [5e-8, 1e-8]]},
            r"process_noise_cov.*symmetric",
        ),
        (
            {"plant.process_noise_cov": [[1e-6, 1e-5], [1e-5, 1e-8]]},
            r"process_noise_cov.*positive semi-definite.*allowed >= 0",
        ),
        ({"plant.process_noise_cov": [[1e-6, 0.0, 0.0]]}, r"process_noise_cov.*shape"),
        ({"twin.max_sensors": 0}, r"twin\.max_sensors.*allowed \[1, inf\)"),
        ({"twin.max_sensors": 2.5}, r"twin\.max_sensors.*integer"),
        (
            {"network.sensors_per_feature": [0, 0]},
            r"network\.sensors_per_feature gives M = 0.*allowed M in \[1, 10000\]",
        ),
        ({"network.sensors_per_feature": [-1, 3]}, r"sensors_per_feature\[0\].*allowed \[0, inf\)"),
        (
            {"network.sensors_per_feature": [3]},
            r"noise_std_range.*per entry of.*sensors_per_feature",
        ),
        (
            {"network.sensors_per_feature": [3], "network.noise_std_range": [[0.1, 0.2]]},
            r"network\.sensors_per_feature must have 2 entries",
        ),
        ({"channel.outage_probability": 0.0}, r"outage_probability.*allowed \[1e-30, 1\)"),
        ({"channel.outage_probability": 1.0}, r"outage_probability.*allowed \[1e-30, 1\)"),
        ({"channel.outage_probability": 1.5}, r"outage_probability.*allowed \[1e-30, 1\)"),
        ({"channel.max_latency_s": 0.0}, r"channel\.max_latency_s.*allowed \(0, inf\)"),
        ({"channel.max_latency_s": -5e-3}, r"channel\.max_latency_s.*allowed \(0, inf\)"),
        ({"channel.rician_factor_db": math.nan}, r"channel\.rician_factor_db must be finite"),
        ({"channel.rician_factor_db": math.inf}, r"channel\.rician_factor_db must be finite"),
        ({"channel.rician_factor_db": "15 dB"}, r"channel\.rician_factor_db must be a number"),
        ({"channel.rician_factor_db": 1e4}, r"channel\.rician_factor_db.*allowed \[-100, 80\]"),
        ({"channel.rician_factor_db": -1e4}, r"channel\.rician_factor_db.*allowed \[-100, 80\]"),
        ({"channel.bandwidth_hz": 0.0}, r"channel\.bandwidth_hz.*allowed \[1, 1e\+12\]"),
        ({"channel.bandwidth_hz": -5e6}, r"channel\.bandwidth_hz.*allowed \[1, 1e\+12\]"),
        ({"channel.power_method": "newton"}, r"channel\.power_method.*allowed exact, azari"),
        (
            {"network.sensors": [{"H": [[1, 0, 0]], "noise_cov": [[0.01]], "distance": 5}]},
            r"network\.sensors\[0\]\.H has shape \(1, 3\), expected \(D, K\) with K = 2",
        ),
        (
            {"network.sensors": [{"H": [[1, 0]], "noise_cov": [[-0.01]], "distance": 5}]},
            r"network\.sensors\[0\]\.noise_cov.*positive",
        ),
        (
            {"network.sensors": [{"H": [[1, 0]], "noise_cov": [[0.01]], "distance": 0}]},
            r"network\.sensors\[0\]\.distance.*allowed \[0.001, 1e\+06\]",
        ),
        (
            {"network.sensors": [{"H": [[1, 0]], "noise_cov": [[0.01]]}]},
            r"network\.sensors\[0\] is missing \['distance'\]",
        ),
        (
            {"network.min_distance": 30.0},
            r"network\.min_distance.*allowed \[0.001, network\.max_distance = 20",
        ),
        ({"agent.eta_max": 0.5}, r"agent\.eta_max.*allowed \(agent\.eta_min"),
    ],
)
def test_bad_values_name_the_field_and_the_allowed_range(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config().with_overrides(overrides)


def test_dataclass_replace_is_validated_too():
    with pytest.raises(ConfigError, match=r"channel\.outage_probability.*allowed \[1e-30, 1\)"):
        dataclasses.replace(ChannelConfig(), outage_probability=2.0)


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


def test_unknown_override_field_suggests_the_right_one():
    with pytest.raises(
        ConfigError, match=r"channel\.outage_prob; did you mean 'outage_probability'"
    ):
        load_config().with_overrides({"channel.outage_prob": 1e-3})
    with pytest.raises(ConfigError, match=r"config\.chanel; did you mean 'channel'"):
        load_config().with_overrides({"chanel.outage_probability": 1e-3})
    with pytest.raises(ConfigError, match=r"section\.field"):
        load_config().with_overrides({"channel": 1e-3})


def test_unknown_key_in_a_toml_file(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text("[twin]\nmax_sensor = 4\n")
    with pytest.raises(ConfigError, match=r"twin\.max_sensor; did you mean 'max_sensors'"):
        load_config(path)
    path.write_text("[twinn]\nmax_sensors = 4\n")
    with pytest.raises(ConfigError, match=r"config\.twinn; did you mean 'twin'"):
        load_config(path)


def test_toml_file_values_overrides_and_file_errors(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("[twin]\nmax_sensors = 4\n[channel]\noutage_probability = 1e-3\n")
    cfg = load_config(path, overrides={"twin.max_sensors": 6})
    assert (cfg.twin.max_sensors, cfg.channel.outage_probability) == (6, 1e-3)
    assert cfg.network == load_config().network  # the rest keeps the defaults
    path.write_text("[channel]\noutage_probability = nan\n")
    with pytest.raises(ConfigError, match=r"channel\.outage_probability must be finite"):
        load_config(path)
    path.write_text("[twin\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(path)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")


def test_explicit_sensors_round_trip():
    sensors = [
        {
            "H": [[1.0, 0.0], [0.0, 1.0]],
            "noise_cov": [[0.01, 0.002], [0.002, 0.001]],
            "distance": 5,
        },
        {"H": [[1.0, 1.0], [1.0, -1.0]], "noise_cov": [[0.02, 0.0], [0.0, 0.02]], "distance": 9},
    ]
    cfg = load_config().with_overrides({"network.sensors": sensors})
    assert cfg.network.n_sensors == 2
    assert cfg.network.sensors[0].noise_cov == ((0.01, 0.002), (0.002, 0.001))
    assert cfg.with_overrides({}) == cfg  # to_dict and back is lossless
    with pytest.raises(ConfigError, match=r"network\.sensors\[1\]\.H has D = 1 rows"):
        load_config().with_overrides(
            {"network.sensors": [sensors[0], {"H": [[1, 0]], "noise_cov": [[0.1]], "distance": 2}]}
        )


# --- issue 7: the probes, as written there ---------------------------------------------------
# Each probe: the --set strings a user typed, and the error it must give (the field, and the
# allowed range or the expected type).
PROBES = [
    (["channel.rician_factor_db=200"], r"channel\.rician_factor_db = 200 .*allowed \[-100, 80\]"),
    (["channel.path_loss_exponent=1e308"], r"channel\.path_loss_exponent .*allowed \[1, 8\]"),
    (
        ["twin.initial_variance=[1e308,1e308]"],
        r"twin\.initial_variance\[0\] = 1e\+308 .*allowed \[0, 1e\+100\]",
    ),
    (["channel.noise_power_dbm=1e6"], r"channel\.noise_power_dbm .*allowed \[-200, 100\]"),
    (["channel.packet_bits=1e308"], r"channel\.packet_bits / .*allowed \(0, 40\]"),
    (["network.sensors_per_feature=5"], r"network\.sensors_per_feature must be a list of integ"),
    (["ppo.net_arch=64"], r"ppo\.net_arch must be a list of integers, got 64"),
    (["network.sensors=5"], r"network\.sensors must be a list of tables, got 5"),
    (["plant.name={a=1}"], r"plant\.name must be a string, got \{'a': 1\}"),
    (['ppo.use_sde="yes"'], r"ppo\.use_sde must be a boolean \(true or false\), got 'yes'"),
    (["ppo.use_sde=yes"], r"ppo\.use_sde must be a boolean"),
    (["ppo.normalize_observations=1"], r"ppo\.normalize_observations must be a boolean"),
    (['ppo.normalize_rewards="false"'], r"ppo\.normalize_rewards must be a boolean"),
    (
        ["ppo.n_envs=1", "ppo.n_steps=1", "ppo.batch_size=1"],
        r"ppo\.n_steps \* ppo\.n_envs = 1 \* 1 = 1 is out of range: allowed \[2, 1048576\] "
        r"\(Stable-Baselines3 asserts n_steps \* n_envs > 1",
    ),
    (["ppo.batch_size=1"], r"ppo\.batch_size = 1 .*allowed a divisor > 1 of .* = 1024"),
    (["ppo.batch_size=100"], r"ppo\.batch_size = 100 .*divisor > 1 of ppo\.n_steps \* ppo\.n"),
    (["ppo.batch_size=2048"], r"ppo\.batch_size = 2048 .*divisor"),
    (["ppo.n_envs=2000"], r"ppo\.n_envs = 2000 .*allowed \[1, 1024\]"),
    (["ppo.n_steps=1048576"], r"ppo\.n_steps \* ppo\.n_envs = 1048576 \* 8 .*\[2, 1048576\]"),
    (["ppo.net_arch=[4096]"], r"ppo\.net_arch\[0\] = 4096 .*allowed \[1, 1024\]"),
    (["ppo.net_arch=[8,8,8,8,8,8,8,8,8]"], r"ppo\.net_arch has 9 hidden layers: allowed at most 8"),
    (["network.sensors_per_feature=[6000, 6000]"], r"gives M = 12000 .*allowed M in \[1, 10000\]"),
    (["twin.initial_mean=[1e308, 0]"], r"twin\.initial_mean\[0\] .*\[-1.2, 0.6\] \(the state bo"),
    (
        ["plant.process_noise_cov=[[1e308, 0], [0, 1e308]]"],
        r"plant\.process_noise_cov\[0\]\[0\] = 1e\+308 .*allowed \[-1e\+100, 1e\+100\]",
    ),
    (
        ["network.noise_std_range=[[1e-160, 1e-150], [0.001, 0.01]]"],
        r"network\.noise_std_range\[0\]\[0\] = 1e-160 .*allowed \[1e-50, 1e\+49\]",
    ),
    (
        ["network.sensors=[{H = [[1, 0]], noise_cov = [[1e-200]], distance = 5}]"],
        r"network\.sensors\[0\]\.noise_cov must be positive definite with eigenvalues in \[1e-100,",
    ),
    (["twin.dt_requirement=[1e-300, 0.001]"], r"twin\.dt_requirement\[0\] .*\[1e-100, 1e\+100\]"),
    (["agent.eta_max=1e200"], r"agent\.eta_max = 1e\+200 .*allowed \[1e-100, 1e\+100\]"),
    (["agent.kappa=1e200"], r"agent\.kappa = 1e\+200 .*allowed \[0, 1e\+100\]"),
]


@pytest.mark.parametrize(("texts", "message"), PROBES)
def test_probes_given_as_set_strings(texts, message):
    with pytest.raises(ConfigError, match=message):
        load_config(overrides=dict(parse_override(t) for t in texts))


@pytest.mark.parametrize(("texts", "message"), PROBES)
def test_probes_given_from_python(texts, message):
    overrides = {}
    for text in texts:
        key, _, raw = text.partition("=")
        overrides[key] = tomllib.loads(f"v = {raw}")["v"] if raw != "yes" else raw
    with pytest.raises(ConfigError, match=message):
        load_config(overrides=overrides)


# --- every field checks its type -------------------------------------------------------------
def _expected_type(default, annotation: str) -> str:
    if default is None:  # optional: channel.max_power_w (None: no limit), twin.model_error_cov
        return "list" if "Matrix" in annotation else "number"
    for kind, word in ((bool, "boolean"), (int, "integer"), (float, "number"), (str, "string")):
        if isinstance(default, kind):
            return word
    return "table" if isinstance(default, dict) else "list"


def _typical(section: str, f: dataclasses.Field):
    """A value of the field's type: its default where it has one (packet_bits is a float even
    where a TOML file writes 1024), else the paper config's value."""
    if f.default is not dataclasses.MISSING:
        return f.default
    return getattr(getattr(load_config(), section), f.name)


FIELDS = [
    (f"{section.name}.{f.name}", _typical(section.name, f), str(f.type))
    for section in dataclasses.fields(Config)
    for f in dataclasses.fields(getattr(load_config(), section.name))
]


@pytest.mark.parametrize(("dotted", "default", "annotation"), FIELDS, ids=[d for d, *_ in FIELDS])
def test_every_field_refuses_a_value_of_the_wrong_type(dotted, default, annotation):
    expected = _expected_type(default, annotation)
    wrong = 5 if expected == "table" else {"a": 1}
    with pytest.raises(ConfigError, match=rf"^{re.escape(dotted)}( \(C\))? must be an? {expected}"):
        load_config().with_overrides({dotted: wrong})
    if expected in ("integer", "number", "boolean", "string"):  # nor a value of another scalar type
        other = "x" if expected != "string" else 5
        with pytest.raises(ConfigError, match=rf"^{re.escape(dotted)}.* must be an? {expected}"):
            load_config().with_overrides({dotted: other})


def test_integers_are_not_booleans_nor_floats():
    for value in (True, 5.0):
        with pytest.raises(ConfigError, match=r"ppo\.n_epochs must be an integer"):
            load_config().with_overrides({"ppo.n_epochs": value})
    with pytest.raises(
        ConfigError,
        match=r"channel\.system_gain must be a number in \[1e-10, 1e\+10\] \(.*\), got True",
    ):
        load_config().with_overrides({"channel.system_gain": True})


# --- the limits found by test: the end holds, just beyond is refused --------------------------
def _power(config: Config) -> np.ndarray:
    network = network_from_config(config)
    return required_power(network.distance, config.channel)


BOTH = ("low", "high")
LIMITS = [
    ("channel.rician_factor_db", RICIAN_FACTOR_DB, {}, BOTH),
    ("channel.rician_factor_db", RICIAN_FACTOR_DB, {"channel.power_method": "azari"}, ["high"]),
    ("channel.rician_factor_db", RICIAN_FACTOR_DB, {"channel.outage_probability": 1e-30}, BOTH),
    ("channel.outage_probability", OUTAGE_PROBABILITY, {"channel.rician_factor_db": 80.0}, BOTH),
    ("channel.outage_probability", OUTAGE_PROBABILITY, {"channel.rician_factor_db": -100.0}, BOTH),
    ("channel.path_loss_exponent", PATH_LOSS_EXPONENT, {"network.max_distance": 1e6}, BOTH),
    ("channel.noise_power_dbm", NOISE_POWER_DBM, {"network.max_distance": 1e6}, BOTH),
    ("channel.bandwidth_hz", BANDWIDTH, {"channel.packet_bits": 1e-3}, BOTH),
    ("channel.system_gain", SYSTEM_GAIN, {}, BOTH),
    ("network.max_distance", DISTANCE, {"channel.path_loss_exponent": 8.0}, BOTH),
]
CASES = [(*limit[:3], end) for limit in LIMITS for end in limit[3]]


@pytest.mark.parametrize(("dotted", "allowed", "others", "end"), CASES)
def test_each_end_of_a_range_gives_a_finite_power_and_beyond_it_is_refused(
    dotted, allowed, others, end
):
    limit = getattr(allowed, end)
    if dotted == "network.max_distance" and end == "low":
        others = others | {"network.min_distance": limit}
    if getattr(allowed, f"{end}_open"):  # an open end: the nearest float inside holds
        limit = math.nextafter(limit, allowed.high if end == "low" else allowed.low)
    power = _power(load_config().with_overrides(others | {dotted: limit}))
    assert np.all(np.isfinite(power) & (power > 0)), (dotted, limit, power)
    beyond = math.nextafter(limit, -math.inf if end == "low" else math.inf)
    with pytest.raises(ConfigError, match=rf"{re.escape(dotted)} = .* is out of range: allowed"):
        load_config().with_overrides(others | {dotted: beyond})


@pytest.mark.parametrize("eps", [OUTAGE_PROBABILITY.low, 1e-5, 0.5, 1 - 1e-12])
@pytest.mark.parametrize("g_db", np.linspace(RICIAN_FACTOR_DB.low, RICIAN_FACTOR_DB.high, 15))
def test_the_exact_inverse_is_accurate_over_the_allowed_rician_factors_and_outages(g_db, eps):
    """Why the Rician factor stops at 80 dB and eps at 1e-30: y_Q inverts the outage there."""
    g = 10 ** (g_db / 10)
    y = y_q_exact(g, eps)
    np.testing.assert_allclose(stats.ncx2.cdf(y * y, 2, 2 * g), eps, rtol=1e-6)


def test_beyond_the_limits_the_exact_inverse_fails():
    """The ranges are needed: above ~100 dB the inverse is NaN, below ~1e-44 it is wrong."""
    assert not np.isfinite(y_q_exact(10 ** (110 / 10), 1e-5))
    assert not np.isfinite(y_q_exact(10 ** (200 / 10), 1e-5))  # the probe of issue 7
    g, eps = 10 ** (20 / 10), 1e-50
    y = y_q_exact(g, eps)
    assert not math.isclose(stats.ncx2.cdf(y * y, 2, 2 * g), eps, rel_tol=1e-3)


def test_the_largest_variance_keeps_the_ekf_predict_finite_and_1e308_does_not():
    config = load_config().with_overrides({"twin.initial_variance": [VARIANCE.high] * 2})
    plant = make_plant(config.plant.name, config.plant.process_noise_cov)
    mean = np.array([config.twin.initial_mean])
    for variance, finite in ((VARIANCE.high, True), (1e308, False)):
        with np.errstate(over="ignore", invalid="ignore"):
            _, cov = ekf.predict(mean, np.diag([variance] * 2)[None], plant, np.zeros(1))
        assert np.all(np.isfinite(cov)) == finite
    with pytest.raises(ConfigError, match=r"twin\.initial_variance\[1\] .*allowed \[0, 1e\+100\]"):
        load_config().with_overrides({"twin.initial_variance": [0.1, math.nextafter(1e100, 2e100)]})


def test_the_noise_std_ends_keep_the_readings_information_finite():
    """Measured: below a noise std of about 7.5e-155 (a variance under ~1e-308) a reading's
    information H^T C_w^-1 H overflows, and the EKF's update gives NaN."""
    for std in (NOISE_STD.low, NOISE_STD.high):
        config = load_config().with_overrides({"network.noise_std_range": [[std, std]] * 2})
        network = network_from_config(config)
        assert np.all(np.isfinite(network.information.sum(axis=0)))
    tiny = SensorNetwork(H=[[[1.0, 0.0]]], noise_cov=[[[1e-320]]], distance=[5.0])
    with np.errstate(all="ignore"):
        assert not np.all(np.isfinite(tiny.information))


@pytest.mark.parametrize("end", BOTH)
def test_the_noise_scale_ends_keep_the_scaled_stds_within_the_noise_std_range(end):
    """network.noise_scale * network.noise_std_range must lie in NOISE_STD: with unit stds the
    allowed scales are NOISE_STD itself; the end holds (finite information), beyond is refused."""
    unit = {"network.noise_std_range": [[1.0, 1.0]] * 2}
    limit = getattr(NOISE_STD, end)
    network = network_from_config(
        load_config().with_overrides(unit | {"network.noise_scale": limit})
    )
    np.testing.assert_allclose(np.sqrt(network.noise_cov[:, 0, 0]), limit, rtol=1e-15)
    assert np.all(np.isfinite(network.information.sum(axis=0)))
    beyond = math.nextafter(limit, -math.inf if end == "low" else math.inf)
    with pytest.raises(
        ConfigError, match=r"^network\.noise_scale = .* is out of range: allowed \[1e-50, 1e\+49\]"
    ):
        load_config().with_overrides(unit | {"network.noise_scale": beyond})


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        # 0.1's low-noise stds span 0.001 to 0.1: the allowed scales are 1e-50 / 0.001 to
        # 1e49 / 0.1.
        ({"network.noise_scale": 0.0}, r"allowed \[1e-47, 1e\+50\] \(noise_scale \* network"),
        ({"network.noise_scale": -2.0}, r"allowed \[1e-47, 1e\+50\]"),
        ({"network.noise_scale": 1e51}, r"allowed \[1e-47, 1e\+50\]"),
        ({"network.noise_scale": math.inf}, r"must be finite"),
        # Listed SAs: noise_scale^2 * C_w needs eigenvalues >= 1e-100 and entries <= 1e100.
        (
            {
                "network.sensors": [{"H": [[1.0, 0.0]], "noise_cov": [[1e-4]], "distance": 5}],
                "network.noise_scale": 1.1e52,
            },
            r"allowed \[1e-48, 1e\+52\] \(noise_scale\^2 \* network\.sensors",
        ),
    ],
)
def test_a_bad_noise_scale_names_the_field_and_the_scales_this_network_allows(overrides, message):
    with pytest.raises(ConfigError, match=rf"^network\.noise_scale .*{message}"):
        load_config(LOW_NOISE).with_overrides(overrides)


def test_the_noise_scale_ends_for_listed_sensors_keep_the_information_finite():
    sensors = [{"H": [[1.0, 0.0]], "noise_cov": [[1e-4]], "distance": 5}]
    for scale in (1e-48, 1e52):
        config = load_config().with_overrides(
            {"network.sensors": sensors, "network.noise_scale": scale}
        )
        assert np.all(np.isfinite(network_from_config(config).information))


def test_the_spectral_efficiency_limit_holds_at_40_bits_per_hz_and_not_beyond():
    channel = load_config().channel
    bits_at_limit = SPECTRAL_EFFICIENCY.high * channel.max_latency_s * channel.bandwidth_hz
    power = _power(load_config().with_overrides({"channel.packet_bits": bits_at_limit}))
    assert np.all(np.isfinite(power) & (power > 0))
    with pytest.raises(ConfigError, match=r"channel\.packet_bits / .*allowed \(0, 40\]"):
        load_config().with_overrides({"channel.packet_bits": bits_at_limit * (1 + 1e-12)})


# --- Lemma 1's power, checked once the channel and the network are built ----------------------
@pytest.mark.parametrize(
    "overrides",
    [
        {"channel.max_latency_s": 1e300},  # theta = 2^(D / (tau W)) - 1 rounds to 0
        {"channel.packet_bits": 1e-20},
    ],
)
def test_a_power_that_rounds_to_zero_is_refused_naming_the_fields(overrides):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=overrides)
    message = str(err.value)
    assert "Lemma 1 gives no finite positive power" in message and "[0. 0.] W" in message
    for name in [f"channel.{f.name}" for f in dataclasses.fields(ChannelConfig)]:
        assert name in message, name
    assert "network.min_distance, network.max_distance" in message


def test_azari_outside_its_validity_is_refused_up_front():
    overrides = {"channel.power_method": "azari", "channel.rician_factor_db": 0.0}
    with pytest.raises(ConfigError, match=r"Lemma 1 .*Azari's approximation needs a strong line"):
        load_config(overrides=overrides)
    assert load_config().with_overrides({"channel.rician_factor_db": 0.0})  # the exact method works


def test_check_power_names_the_explicit_sensors_at_the_extremes(monkeypatch):
    sensors = [{"H": [[1.0, 0.0]], "noise_cov": [[0.01]], "distance": d} for d in (5.0, 2.0, 9.0)]
    config = load_config().with_overrides({"network.sensors": sensors})
    bad = dataclasses.replace(config.channel, max_latency_s=1e300)
    with pytest.raises(
        ConfigError, match=r"network\.sensors\[1\]\.distance, network\.sensors\[2\]"
    ):
        check_power(bad, config.network)
    check_power(config.channel, config.network)  # the valid one passes


# --- types and registries ----------------------------------------------------------------------
def test_scheme_timesteps_follow_the_scheme_registry(monkeypatch):
    with pytest.raises(
        ConfigError,
        match=r"unknown scheme ppo\.scheme_timesteps\.energy_voi; did you mean 'energy'\?",
    ):
        load_config(overrides={"ppo.scheme_timesteps": {"energy_voi": 5}})
    monkeypatch.setitem(SCHEME_REGISTRY, "energy_voi", SCHEME_REGISTRY["reverb"])
    cfg = load_config().with_overrides({"ppo.scheme_timesteps": {"energy_voi": 5}})
    assert cfg.ppo.timesteps_for("energy_voi") == 5


def test_parse_override_of_what_toml_cannot_hold():
    with pytest.raises(ConfigError, match=r"twin\.max_sensors = .* is not a value: Exceeds"):
        parse_override("twin.max_sensors=" + "9" * 5000)
    # A newline could define a second key; the whole text is then one (bad) word.
    assert parse_override("ppo.n_envs=1\nw = 2") == ("ppo.n_envs", "1\nw = 2")


def test_a_config_file_that_is_not_text_or_has_a_huge_integer(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe\x00[twin]")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(path)
    path.write_text("[twin]\nmax_sensors = " + "9" * 5000 + "\n")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(path)


def test_huge_integers_and_negative_zero():
    with pytest.raises(ConfigError, match=r"channel\.system_gain must be finite, got 1000"):
        load_config().with_overrides({"channel.system_gain": 10**400})
    with pytest.raises(ConfigError, match=r"ppo\.n_envs = 1000000000000000.* allowed \[1, 1024\]"):
        load_config().with_overrides({"ppo.n_envs": 10**30})
    with pytest.raises(ConfigError, match=r"channel\.bandwidth_hz = -0\.0 is out of range"):
        load_config().with_overrides({"channel.bandwidth_hz": -0.0})
    assert load_config().with_overrides({"twin.initial_variance": [-0.0, 1e-8]})  # -0.0 >= 0


def test_the_packaged_configs_load():
    for path in plant_config_path(DEFAULT_PLANT).parent.glob("*.toml"):
        config = load_config(path)
        assert np.all(np.isfinite(_power(config)))


def test_configs_are_layered_plant_scenario_user_then_set(tmp_path):
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(
        '[plant]\nname = "pendulum"\n[twin]\nmax_sensors = 6\n[ppo]\nn_epochs = 3\n'
    )
    user = tmp_path / "mine.toml"
    user.write_text("[twin]\nmax_sensors = 4\n[channel]\npath_loss_exponent = 3.0\n")
    config = load_config([scenario, user], {"channel.path_loss_exponent": 2.0})
    pendulum = load_config(overrides={"plant.name": "pendulum"})
    assert config.plant == pendulum.plant  # the plant's defaults underneath
    assert config.network == pendulum.network
    assert config.ppo.n_epochs == 3  # the scenario
    assert config.twin.max_sensors == 4  # the user's file over the scenario
    assert config.twin.dt_requirement == pendulum.twin.dt_requirement  # a section merges
    assert config.channel.path_loss_exponent == 2.0  # --set last
    assert load_config() == load_config([]) == load_config(None)


def test_the_cli_layers_repeated_config_files(tmp_path, capsys):
    from reverb_twin.cli import main

    scenario = tmp_path / "scenario.toml"
    scenario.write_text('[plant]\nname = "pendulum"\n')
    user = tmp_path / "mine.toml"
    user.write_text("[twin]\nmax_sensors = 4\n")
    assert main(["config", "--config", str(scenario), "--config", str(user)]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["plant"]["name"] == "pendulum" and shown["twin"]["max_sensors"] == 4


# --- plant.process_noise_scale: one scalar on C_u, applied in the world and the twin alike ------
def test_process_noise_scale_multiplies_c_u_in_the_world_and_the_twin():
    from reverb_twin.core.engine import TwinEngine

    config = load_config()
    c_u = np.array(config.plant.process_noise_cov)
    doubled = TwinEngine(config.with_overrides({"plant.process_noise_scale": 2.0}), "error", 4)
    unit = TwinEngine(config, "error", 4)
    error = np.array(config.twin.model_error_cov or np.zeros_like(c_u))
    np.testing.assert_allclose(doubled.twin.plant.process_noise_cov, 4 * c_u + error)
    # The world draws from C_u; the twin's Q adds twin.model_error_cov to it.
    np.testing.assert_array_equal(doubled.world.plant.process_noise_cov, 4 * c_u)
    # The world: the same draws, twice the noise (the state far from the bounds: no clip).
    state, action = np.tile([-0.5, 0.0], (4, 1)), np.zeros((4, 1))
    noise = [
        engine.world.advance(state, action, np.random.default_rng(5))
        - engine.plant.step(state, action)
        for engine in (unit, doubled)
    ]
    np.testing.assert_allclose(noise[1], 2 * noise[0], rtol=1e-12)
    # The twin's model: the EKF's predicted covariance adds 4 C_u.
    cov = np.diag([1e-4, 1e-6])[None]
    priors = [
        ekf.predict(state[:1], cov, engine.plant, action[:1])[1] for engine in (unit, doubled)
    ]
    np.testing.assert_allclose(priors[1] - priors[0], 3 * c_u[None], rtol=1e-9, atol=1e-20)


def test_process_noise_scale_one_runs_the_episodes_of_the_unscaled_c_u(monkeypatch):
    from reverb_twin.agents import EnergyPumpingController
    from reverb_twin.core.config.schema import PlantConfig
    from reverb_twin.simulation.montecarlo import run_monte_carlo

    config = load_config(overrides={"plant.max_episode_steps": 30, "plant.process_noise_scale": 1})

    def episodes():
        controller = EnergyPumpingController("reverb", config)
        return run_monte_carlo("reverb", controller, config, 4, seed=3, progress=False).columns

    scaled = episodes()
    # Before the scale existed: the plant took plant.process_noise_cov as it is.
    monkeypatch.setattr(
        PlantConfig, "scaled_process_noise_cov", property(lambda p: p.process_noise_cov)
    )
    unscaled = episodes()
    for name, values in unscaled.items():
        np.testing.assert_array_equal(scaled[name], values, err_msg=name)


@pytest.mark.parametrize(
    ("scale", "message"),
    [
        (0.0, r"= 0.0 is out of range: allowed \(0, 1e\+53\]"),
        (-1.0, r"allowed \(0, 1e\+53\]"),
        (1.1e53, r"allowed \(0, 1e\+53\] \(process_noise_scale\^2 \* plant\.process_noise_cov"),
        (math.inf, r"must be finite"),
    ],
)
def test_a_bad_process_noise_scale_names_the_field_and_the_range(scale, message):
    with pytest.raises(ConfigError, match=rf"^plant\.process_noise_scale .*{message}"):
        load_config().with_overrides({"plant.process_noise_scale": scale})


@pytest.mark.parametrize("value", [1e30, -1e30, 40.5, -52.0])
def test_a_log_std_init_whose_exp_overflows_is_refused_naming_the_field_and_the_range(value):
    # exp(2 log_std_init) overflows float32 above about 44 (and exp(1e30) is an OverflowError):
    # refused with the range a policy file's log_std_init is held to.
    message = r"^ppo\.log_std_init = \S+ is out of range: allowed \[-40, 40\] \(the exploration"
    with pytest.raises(ConfigError, match=message):
        load_config(overrides={"ppo.log_std_init": value})
    assert load_config(overrides={"ppo.log_std_init": -40.0}).ppo.log_std_init == -40.0
