"""Fuzz ``--set``: a random field, with a random value of a random type, typed as the CLI takes it
(``section.field=VALUE``, VALUE a TOML literal or a bare word). Every outcome must be a valid
config, whose Lemma 1 power of every SA and initial belief are finite, or a ConfigError that names
the field. Anything else (TypeError, OverflowError, ZeroDivisionError, ...) is a bug.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from reverb_twin.core import ekf
from reverb_twin.core.config.checks import POSITIVE, ConfigError, Range
from reverb_twin.core.config.schema import (
    BANDWIDTH,
    DISTANCE,
    NOISE_POWER_DBM,
    OUTAGE_PROBABILITY,
    PATH_LOSS_EXPONENT,
    RICIAN_FACTOR_DB,
    SYSTEM_GAIN,
    Config,
)
from reverb_twin.core.loading import load_config, parse_override
from reverb_twin.core.plants import make_plant
from reverb_twin.core.plants.base import action_dim
from reverb_twin.core.radio.channel import required_power
from reverb_twin.core.radio.sensors import network_from_config

SECTIONS = {s.name: getattr(load_config(), s.name) for s in dataclasses.fields(Config)}
REAL_FIELDS = [
    f"{name}.{f.name}" for name, sec in SECTIONS.items() for f in dataclasses.fields(sec)
]
UNKNOWN_FIELDS = ["channel.nosuch", "nosuch.field", "twin", "ppo.", ".n_envs", "ppo.n_envs.x"]

SPECIAL_NUMBERS = [0, 1, -1, 2, 3, 8, 64, 256, 1024, 2**20, 2**63, 10**30, 10**400]
SPECIAL_FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 4.5e307, -0.0, 5e-324, 1e-300, 0.5]
WORDS = ["exact", "azari", "mountain_car", "pendulum", "reverb", "traditional", "yes", "", "x y"]

scalars = st.one_of(
    st.integers(),
    st.sampled_from(SPECIAL_NUMBERS),
    st.floats(),
    st.sampled_from(SPECIAL_FLOATS),
    st.floats(-3.0, 100.0),  # near the defaults, so that valid configs come up too
    st.booleans(),
    st.text(max_size=8),
    st.sampled_from(WORDS),
)
keys = st.one_of(st.sampled_from(["H", "noise_cov", "distance", "traditional", "a"]), st.text())
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(keys, inner, max_size=3),
    max_leaves=12,
)
small = st.floats(1e-3, 10.0)
# Structured values of the right shape, so that the checks behind the type checks run too.
plausible = st.one_of(
    st.lists(small, min_size=1, max_size=3),
    st.lists(st.lists(small, min_size=2, max_size=2), min_size=1, max_size=3),
    st.lists(st.integers(-1, 6000), min_size=1, max_size=3),
    st.lists(
        st.fixed_dictionaries(
            {
                "H": st.just([[1.0, 0.0]]) | st.just([[0.0, 1.0]]) | st.just([[1.0, 0.0, 0.0]]),
                "noise_cov": st.just([[0.01]]) | st.just([[0.0]]) | st.just([[1e308]]),
                "distance": scalars,
            }
        ),
        max_size=3,
    ),
    st.dictionaries(st.sampled_from(["traditional", "reverb", "nope"]), scalars, max_size=2),
)


def toml(value) -> str:
    """``value`` as a TOML literal."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(map(toml, value)) + "]"
    return "{" + ", ".join(f"{toml(k)} = {toml(v)}" for k, v in value.items()) + "}"


def near(default) -> st.SearchStrategy:
    """Values of the default's type and shape around it: many of these configs are valid."""
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        return st.integers(default // 2, 2 * default + 2)
    if isinstance(default, float):
        ends = sorted([default / 2, 2 * default]) if default else [0.0, 1.0]
        return st.floats(*ends)
    if isinstance(default, str):
        return st.sampled_from([default, *WORDS])
    if isinstance(default, dict):
        return st.dictionaries(st.sampled_from(["traditional", "reverb"]), st.integers(1, 10**6))
    if not default:  # network.sensors
        return plausible
    return st.tuples(*map(near, default)).map(list)


# Magnitudes from subnormal to the largest float, of either sign.
magnitudes = st.tuples(st.sampled_from([1.0, -1.0]), st.floats(-320.0, 308.0)).map(
    lambda sign_exponent: sign_exponent[0] * 10.0 ** sign_exponent[1]
)


def hostile(default) -> st.SearchStrategy:
    """Values of the default's type and shape, mostly out of range, huge, tiny or special."""
    if isinstance(default, bool):
        return scalars
    if isinstance(default, int | float):
        specials = st.sampled_from(SPECIAL_NUMBERS) | st.sampled_from(SPECIAL_FLOATS)
        return st.one_of(specials, specials, magnitudes, st.integers(), st.floats())
    if isinstance(default, str):
        return st.sampled_from(WORDS) | st.text(max_size=8)
    if isinstance(default, dict):
        return st.dictionaries(st.sampled_from(["traditional", "reverb", "nope"]), hostile(1))
    if not default:  # network.sensors
        return plausible
    same_shape = st.tuples(*map(hostile, default)).map(list)
    return same_shape | st.lists(hostile(default[0]), max_size=len(default) + 1)


# Finite, non-negative and of the right type, so that only a range check refuses them: where a
# model overflows or loses a value to zero if nothing stops it.
EXTREME_FLOATS = [0.0, 5e-324, 1e-300, 1e-100, 1e100, 1e300, 4.5e307, 1e308, 1.7976931348623157e308]
EXTREME_INTS = [0, 1, 2, 2**31, 2**63, 10**30]


def extreme(default) -> st.SearchStrategy:
    """Values of the default's type and shape, each number an extreme magnitude."""
    if isinstance(default, bool | str | dict) or default == ():
        return near(default)
    if isinstance(default, int):
        return st.sampled_from(EXTREME_INTS)
    if isinstance(default, float):
        return st.sampled_from(EXTREME_FLOATS)
    return st.tuples(*map(extreme, default)).map(list)


def _default(dotted: str):
    """The field's default where it has one (its type: packet_bits is a float even where a TOML
    file writes 1024), else the paper config's value."""
    section, _, name = dotted.partition(".")
    (f,) = [f for f in dataclasses.fields(SECTIONS[section]) if f.name == name]
    if f.default is None:  # optional: channel.max_power_w (None: no limit), a model error cov
        return ((0.0, 0.0), (0.0, 0.0)) if "Matrix" in str(f.type) else 1.0
    return f.default if f.default is not dataclasses.MISSING else getattr(SECTIONS[section], name)


bare_words = st.text(st.characters(blacklist_categories=["Cs"]), max_size=12)
rendered = st.one_of(values.map(toml), plausible.map(toml), bare_words)
fields = st.sampled_from(REAL_FIELDS) | st.sampled_from(UNKNOWN_FIELDS)


def own_type(default) -> st.SearchStrategy[str]:
    """A value of the default's type and shape, near it, hostile or extreme, as TOML."""
    return st.one_of(near(default), hostile(default), extreme(default)).map(toml)


typed = st.sampled_from(REAL_FIELDS).flatmap(
    lambda dotted: st.tuples(st.just(dotted), own_type(_default(dotted)))
)


def within(allowed: Range) -> st.SearchStrategy[float]:
    """Values each field's own check accepts: its closed ends, and uniform and log-uniform
    draws in between (positive ranges span many decades)."""
    low = allowed.low if not allowed.low_open else math.nextafter(allowed.low, math.inf)
    high = min(allowed.high, 1e300) if not allowed.high_open else math.nextafter(allowed.high, 0)
    draws = [st.just(low), st.just(high), st.floats(low, high)]
    if low > 0:
        draws.append(st.floats(math.log10(low), math.log10(high)).map(lambda e: 10.0**e))
    return st.one_of(draws).filter(lambda x: x in allowed)


# The fields Lemma 1's power depends on, each drawn within its own range, so that what
# check_power refuses is a combination of them.
POWER_FIELDS = {
    "channel.bandwidth_hz": within(BANDWIDTH),
    "channel.noise_power_dbm": within(NOISE_POWER_DBM),
    "channel.rician_factor_db": within(RICIAN_FACTOR_DB),
    "channel.outage_probability": within(OUTAGE_PROBABILITY),
    "channel.max_latency_s": within(POSITIVE),
    "channel.packet_bits": within(POSITIVE),
    "channel.system_gain": within(SYSTEM_GAIN),
    "channel.path_loss_exponent": within(PATH_LOSS_EXPONENT),
    "channel.power_method": st.sampled_from(["exact", "azari"]),
    "network.max_distance": within(DISTANCE),
}
power_fields = st.sampled_from(sorted(POWER_FIELDS)).flatmap(
    lambda dotted: st.tuples(st.just(dotted), POWER_FIELDS[dotted].map(toml))
)


def _names_the_field(message: str, dotted: str) -> bool:
    """The message names ``dotted``, or, for a section that does not exist, that section."""
    section = dotted.partition(".")[0]
    return dotted in message or (section not in SECTIONS and f"config.{section}" in message)


def _same_type(value, default) -> bool:
    """A value of the default's type: bool is not int, an int is a float, tuples hold alike."""
    if value is None:  # an optional field left out (channel.max_power_w: no limit)
        return True
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(value, bool) and isinstance(default, bool)
    if isinstance(default, float):
        return isinstance(value, int | float)
    if isinstance(default, tuple) and default:
        return isinstance(value, tuple) and all(_same_type(v, default[0]) for v in value)
    return isinstance(value, type(default))


def _check_valid(config: Config) -> None:
    """What a valid config guarantees: every field has its type, Stable-Baselines3's PPO takes
    the [ppo] block without an assertion or a truncated mini-batch, and Lemma 1's power of every
    SA and the initial belief are finite (also after one EKF prediction)."""
    for dotted in REAL_FIELDS:
        section, _, name = dotted.partition(".")
        value = getattr(getattr(config, section), name)
        assert _same_type(value, _default(dotted)), (dotted, value)
    ppo = config.ppo
    rollout = ppo.n_steps * ppo.n_envs
    assert ppo.batch_size > 1 and rollout > 1 and rollout % ppo.batch_size == 0
    network = network_from_config(config)
    power = required_power(network.distance, config.channel)
    assert np.all(np.isfinite(power) & (power > 0)), power
    mean = np.array([config.twin.initial_mean])
    cov = np.diag(config.twin.initial_variance)[None]
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
    plant = make_plant(config.plant.name, config.plant.process_noise_cov)
    prior_mean, prior_cov = ekf.predict(mean, cov, plant, np.zeros((1, action_dim(plant))))
    assert np.all(np.isfinite(prior_mean)) and np.all(np.isfinite(prior_cov))
    assert config.with_overrides({}) == config  # it round-trips through to_dict


def _outcome(sets: list[tuple[str, str]]) -> None:
    """Apply ``sets`` as --set strings: a valid config with finite powers and belief, or a
    ConfigError naming one of the fields."""
    texts = [f"{dotted}={value}" for dotted, value in sets]
    try:
        config = load_config(overrides=dict(parse_override(text) for text in texts))
    except ConfigError as err:
        event("ConfigError")
        assert any(_names_the_field(str(err), dotted) for dotted, _ in sets), (texts, str(err))
        return
    event("valid config")
    _check_valid(config)


FUZZ = dict(
    deadline=None,
    derandomize=True,  # a fixed seed: CI runs the same examples every time
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@settings(max_examples=300, **FUZZ)
@given(st.tuples(fields, rendered) | typed)
def test_set_gives_a_valid_config_or_a_config_error_naming_the_field(override):
    _outcome([override])


@pytest.mark.parametrize("dotted", REAL_FIELDS)
@settings(max_examples=15, **FUZZ)
@given(data=st.data())
def test_set_of_each_field(dotted, data):
    """Every field gets its share: values of its own type and of any other."""
    default = _default(dotted)
    value = data.draw(own_type(default) | rendered)
    _outcome([(dotted, value)])


@settings(max_examples=300, **FUZZ)
@given(st.lists(power_fields, min_size=2, max_size=6, unique_by=lambda kv: kv[0]))
def test_set_of_several_channel_fields_at_once(sets):
    """Fields that are valid alone can still give no finite power together."""
    _outcome(sets)
