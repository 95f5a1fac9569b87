"""The one range and type checker of every input: config fields, CLI arguments, spec entries,
and the arguments of the Python functions a user calls (runs, workers, training steps).

Each check raises :class:`ConfigError` in one of two shapes, so that a bad value never reaches
the model and every entry point words its refusal alike:

- ``FIELD = VALUE is out of range: allowed RANGE (WHY)``, or ``... is unknown: allowed A, B``;
- ``FIELD must be KIND in RANGE (WHY), got VALUE``, for a value of the wrong type."""

from __future__ import annotations

import dataclasses
import difflib
import math
import reprlib
from collections.abc import Iterable, Mapping, Sequence, Set
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

Matrix = tuple[tuple[float, ...], ...]


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of its allowed range."""


# --------------------------------------------------------------------------------------------
# Allowed ranges. Each says why its ends are where they are. The model's limits were found by
# test: tests/core/test_config.py computes Lemma 1's power at the ends of the channel's ranges and
# refuses just beyond them, and shows where the inverse Marcum Q and the EKF stop being finite.
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Range:
    """The allowed values of a numeric field, and the reason for its ends."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False
    reason: str = ""

    def __contains__(self, value: float) -> bool:
        above = self.low < value if self.low_open else self.low <= value
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def __str__(self) -> str:
        ends = ", ".join(str(x) if isinstance(x, int) else f"{x:g}" for x in (self.low, self.high))
        text = "([("[not self.low_open] + ends + ")]"[not self.high_open]
        return f"{text} ({self.reason})" if self.reason else text


REAL = Range(-math.inf, math.inf, True, True)
POSITIVE = Range(0, math.inf, True, True)
NON_NEGATIVE = Range(0, math.inf, high_open=True)
COUNT = Range(1, math.inf, high_open=True)
UNIT = Range(0, 1, low_open=True)
VARIANCE = Range(
    1e-100,
    1e100,
    reason="a variance: the EKF's predict overflows above about 4e307, and a reading whose noise "
    "variance is below about 1e-308 has infinite information; these ends leave a wide margin",
)
VARIANCE_OR_ZERO = dataclasses.replace(VARIANCE, low=0)
COVARIANCE_ENTRY = dataclasses.replace(VARIANCE, low=-VARIANCE.high)
SEED = Range(
    0,
    2**63 - 1,
    reason="numpy's SeedSequence takes any non-negative integer, but the episodes tables hold a "
    "base seed in an int64 column",
)
LEGACY_SEED = Range(
    0,
    2**32 - 1,
    reason="Stable-Baselines3 seeds numpy's legacy global generator with a training seed, and "
    "Optuna's sampler seeds a RandomState: both take [0, 2^32)",
)


# --------------------------------------------------------------------------------------------
# Small validators: each names the field and the expected type or the allowed range.
# --------------------------------------------------------------------------------------------
SHORT_REPR = reprlib.Repr()
SHORT_REPR.maxstring = SHORT_REPR.maxother = 60
SHORT_REPR.maxlong = 40


def show(value: Any) -> str:
    """A value as an error message shows it: its repr, shortened."""
    return SHORT_REPR.repr(value)


def out_of_range(name: str, value: Any, allowed: Range | str) -> ConfigError:
    """The ConfigError for ``name = value`` outside ``allowed``, naming both."""
    return ConfigError(f"{name} = {show(value)} is out of range: allowed {allowed}")


def wrong_type(name: str, kind: str, value: Any, allowed: Range = REAL) -> ConfigError:
    """``name`` must be ``kind`` (in ``allowed``, unless any value of the kind would do)."""
    within = "" if allowed == REAL else f" in {allowed}"
    return ConfigError(f"{name} must be {kind}{within}, got {show(value)}")


def check_number(name: str, value: Any, allowed: Range = REAL) -> float:
    """``value`` as a float in ``allowed``, else a ConfigError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise wrong_type(name, "a number", value, allowed)
    try:
        number = float(value)
    except OverflowError:  # an integer beyond float64
        number = math.inf
    if not math.isfinite(number):
        raise ConfigError(f"{name} must be finite, got {show(value)}")
    if number not in allowed:
        raise out_of_range(name, value, allowed)
    return number


def check_integer(name: str, value: Any, allowed: Range) -> int:
    """``value`` as an int in ``allowed`` (not a bool), else a ConfigError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise wrong_type(name, "an integer", value, allowed)
    if value not in allowed:
        raise out_of_range(name, value, allowed)
    return value


def check_boolean(name: str, value: Any) -> bool:
    """``value`` if it is a bool, else a ConfigError naming ``name``."""
    if not isinstance(value, bool):
        raise ConfigError(f"{name} must be a boolean (true or false), got {show(value)}")
    return value


def check_choice(name: str, value: Any, choices: Sequence[str], why: str = "") -> str:
    """``value``, one of ``choices``; ``why`` says where more choices come from, if they can."""
    if not isinstance(value, str):
        raise ConfigError(f"{name} must be a string, got {show(value)}")
    if value not in choices:
        because = f" ({why})" if why else ""
        raise ConfigError(f"{name} = {value!r} is unknown: allowed {', '.join(choices)}{because}")
    return value


def check_names(name: str, value: Any, empty: bool = True) -> tuple[str, ...]:
    """A list of distinct, non-empty names (and at least one unless ``empty``); the caller
    checks each name against its registry."""
    check_list(name, value, "names", empty)
    if not all(isinstance(v, str) and v for v in value):
        raise ConfigError(f"{name} must be a list of names, got {show(value)}")
    check_distinct(name, value)
    return tuple(value)


def check_distinct(name: str, values: Sequence[Any]) -> None:
    """Refuse a list that names a value twice."""
    for i, value in enumerate(values):
        if value in values[:i]:
            raise ConfigError(f"{name} names {value!r} twice")


def check_file(path: Path, what: str, name: str = "") -> Path:
    """``path`` if it is a file, else an error naming it as ``what`` ("config file", ...) and
    the field ``name`` that gave it, if any."""
    if not path.is_file():
        field = f"{name}: " if name else ""
        raise ConfigError(f"{field}{what} {str(path)!r} does not exist")
    return path


def check_table(name: str, value: Any, example: str) -> Mapping:
    """``value`` if it is a mapping (a TOML table), else a ConfigError citing ``example``."""
    if not isinstance(value, Mapping):
        raise ConfigError(f"{name} must be a table such as {example}, got {show(value)}")
    return value


def check_list(name: str, value: Any, of: str, empty: bool = True) -> Sequence:
    """``value``, a list (of ``of``, which the caller checks), and not empty unless ``empty``."""
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise ConfigError(f"{name} must be a list of {of}, got {show(value)}")
    if not value and not empty:
        raise ConfigError(f"{name} is empty: give at least one")
    return value


def check_integers(name: str, value: Any, allowed: Range, empty: bool = True) -> tuple[int, ...]:
    """A list of ints, each in ``allowed`` (empty only if ``empty``), as a tuple."""
    items = check_list(name, value, "integers", empty)
    return tuple(check_integer(f"{name}[{i}]", v, allowed) for i, v in enumerate(items))


def check_vector(
    name: str, value: Any, length: int | None = None, allowed: Range = REAL
) -> tuple[float, ...]:
    """A list of numbers in ``allowed``, of ``length`` if given, as a tuple."""
    items = check_list(name, value, "numbers")
    out = tuple(check_number(f"{name}[{i}]", v, allowed) for i, v in enumerate(items))
    if length is not None and len(out) != length:
        raise ConfigError(
            f"{name} must have {length} entries (one per state feature), got {len(out)}"
        )
    return out


def check_matrix(name: str, value: Any, allowed: Range = REAL) -> Matrix:
    """A non-empty rectangular list of rows of numbers in ``allowed``, as a tuple of tuples."""
    if not check_list(name, value, "rows"):
        raise ConfigError(f"{name} must be a non-empty list of rows, got {show(value)}")
    rows = tuple(check_vector(f"{name}[{i}]", row, allowed=allowed) for i, row in enumerate(value))
    if len({len(r) for r in rows}) != 1:
        raise ConfigError(f"{name} must be rectangular, got row lengths {[len(r) for r in rows]}")
    return rows


def check_covariance(name: str, matrix: Any, size: int | None = None) -> np.ndarray:
    """Validate a covariance: square, symmetric and positive semi-definite, with entries in
    :data:`COVARIANCE_ENTRY`."""
    rows = check_matrix(name, matrix, allowed=COVARIANCE_ENTRY)
    cov = np.array(rows, dtype=np.float64)
    n = cov.shape[0]
    if cov.shape != (n, n) or (size is not None and n != size):
        want = f"({size}, {size})" if size is not None else "square"
        raise ConfigError(f"{name} has shape {cov.shape}, expected {want}")
    scale = max(float(np.max(np.abs(cov))), np.finfo(float).tiny)
    if not np.allclose(cov, cov.T, rtol=0.0, atol=1e-12 * scale):
        raise ConfigError(f"{name} must be symmetric, got {show(rows)}")
    smallest = float(np.linalg.eigvalsh(cov).min())
    if smallest < -1e-12 * scale:
        raise ConfigError(
            f"{name} must be positive semi-definite: its smallest eigenvalue is {smallest:.3g} "
            "(allowed >= 0)"
        )
    return cov


def reject_unknown(
    where: str, data: Mapping[str, Any], allowed: Iterable[str], what: str = "field"
) -> None:
    """Refuse a key of ``data`` not in ``allowed``, naming it as ``where.key`` (``key`` alone
    where ``where`` is empty) with the closest allowed key. ``what`` names the kind of key
    ("field", "key", "scheme"); ``allowed`` lists in its own order, a set sorted."""
    names = sorted(allowed) if isinstance(allowed, Set) else list(allowed)
    for key in data:
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            name = f"{where}.{key}" if where else key
            raise ConfigError(f"unknown {what} {name}{hint} Allowed {what}s: {', '.join(names)}")


def as_tuples(value: Any) -> Any:
    """TOML gives lists; the frozen dataclasses hold tuples so that they hash and compare."""
    if isinstance(value, list | tuple):
        return tuple(as_tuples(v) for v in value)
    return value


# --------------------------------------------------------------------------------------------
# Arrays given to the Python API (the EKF, schedulers, channel, SA network, twin). Each is one
# vectorized pass over the batch, so that a hot path pays a few microseconds for it.
# --------------------------------------------------------------------------------------------
def check_shape(value: object, name: str, shape: tuple[int, ...], symbols: str) -> np.ndarray:
    """``value`` as a float64 array of ``shape``, or a ValueError naming ``name`` and the shape,
    both in ``symbols`` (e.g. "(B, K)") and in numbers."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {symbols} = {shape}") from None
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {symbols} = {shape}, got {array.shape}")
    return array


def check_all_finite(name: str, array: np.ndarray) -> np.ndarray:
    """``array`` if it holds no NaN or infinity, else a ValueError naming ``name`` and, for a
    batch, the first row that does."""
    finite = np.isfinite(array)
    if not finite.all():
        row = ""
        if array.ndim:
            row = f" (row {int(np.flatnonzero(~finite.reshape(len(array), -1).all(axis=1))[0])})"
        raise ValueError(f"{name} must be finite, got NaN or infinity{row}")
    return array


def check_batch(name: str, value: object, tail: tuple[int, ...], symbols: str) -> np.ndarray:
    """A non-empty, finite float64 batch ``(B, *tail)``, B >= 1; ``symbols`` names the shape."""
    array = check_shape(value, name, (np.shape(value)[:1] or (0,))[:1] + tail, symbols)
    if not len(array):
        raise ValueError(f"{name} must have shape {symbols} with B >= 1, got an empty batch")
    return check_all_finite(name, array)


def check_covariances(name: str, cov: np.ndarray) -> np.ndarray:
    """Refuse a batch of covariances (B, K, K) that is not finite, symmetric and positive
    semi-definite, within 1e-9 of each matrix's largest entry (round-off of the Joseph form)."""
    check_all_finite(name, cov)
    k = cov.shape[1]
    diag = np.diagonal(cov, axis1=1, axis2=2)
    if k <= 2:  # the plants of the paper, in closed form: a few vector operations over B
        scale = np.abs(diag).max(axis=1, initial=0.0) + np.finfo(float).tiny
        upper, lower = cov[:, 0, -1], cov[:, -1, 0]
        symmetric = np.abs(upper - lower) <= 1e-9 * scale
        det = diag[:, 0] * diag[:, -1] - upper * lower if k == 2 else 0.0
        ok = (diag.min(axis=1) >= -1e-9 * scale) & (det >= -1e-9 * scale**2)
    else:
        scale = np.abs(cov).max(axis=(1, 2)) + np.finfo(float).tiny
        symmetric = np.all(np.abs(cov - cov.swapaxes(1, 2)) <= 1e-9 * scale[:, None, None], (1, 2))
        ok = np.linalg.eigvalsh(cov)[:, 0] >= -1e-9 * scale
    if not symmetric.all():
        raise ValueError(f"{name} must be symmetric (B, K, K) covariances")
    if not ok.all():
        raise ValueError(
            f"{name} must be positive semi-definite: episode {int(np.flatnonzero(~ok)[0])} "
            "has a negative eigenvalue (allowed >= 0)"
        )
    return cov
