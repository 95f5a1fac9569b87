"""Configuration: the packaged paper set-up, overrides, and clear errors for bad values."""

from __future__ import annotations

import dataclasses
import math

import pytest

from reverb_twin.config import (
    ChannelConfig,
    Config,
    ConfigError,
    load_config,
    paper_config_path,
    parse_override,
)


def test_packaged_paper_config_equals_the_defaults():
    assert paper_config_path().is_file()
    assert load_config() == Config()


def test_with_overrides_returns_a_new_validated_config():
    base = Config()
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
        ({"twin.dt_requirement": [-0.01, 0.001]}, r"dt_requirement\[0\].*allowed \[1e-100, 1e\+100\]"),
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
        ({"network.sensors_per_feature": [0, 0]}, r"network\.sensors_per_feature gives M = 0.*allowed M in \[1, 10000\]"),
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
        ({"channel.power_method": "newton"}, r"channel\.power_method.*allowed 'exact', 'azari'"),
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
        Config().with_overrides(overrides)


def test_dataclass_replace_is_validated_too():
    with pytest.raises(ConfigError, match=r"channel\.outage_probability.*allowed \[1e-30, 1\)"):
        dataclasses.replace(ChannelConfig(), outage_probability=2.0)


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


def test_unknown_override_field_suggests_the_right_one():
    with pytest.raises(
        ConfigError, match=r"channel\.outage_prob; did you mean 'outage_probability'"
    ):
        Config().with_overrides({"channel.outage_prob": 1e-3})
    with pytest.raises(ConfigError, match=r"config\.chanel; did you mean 'channel'"):
        Config().with_overrides({"chanel.outage_probability": 1e-3})
    with pytest.raises(ConfigError, match=r"section\.field"):
        Config().with_overrides({"channel": 1e-3})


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
    assert cfg.network == Config().network  # the rest keeps the defaults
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
    cfg = Config().with_overrides({"network.sensors": sensors})
    assert cfg.network.n_sensors == 2
    assert cfg.network.sensors[0].noise_cov == ((0.01, 0.002), (0.002, 0.001))
    assert cfg.with_overrides({}) == cfg  # to_dict and back is lossless
    with pytest.raises(ConfigError, match=r"network\.sensors\[1\]\.H has D = 1 rows"):
        Config().with_overrides(
            {"network.sensors": [sensors[0], {"H": [[1, 0]], "noise_cov": [[0.1]], "distance": 2}]}
        )
