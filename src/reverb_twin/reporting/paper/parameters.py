"""The paper's Table I and Section V parameters against ours, with where each value comes from
(paper, chosen in docs/design.md, 'Parameters', or overridden)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from reverb_twin.core.loading import load_config
from reverb_twin.reporting.markdown import table


def _get(config: Mapping[str, Any], dotted: str) -> Any:
    value: Any = config
    for part in dotted.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return None
        value = value[part]
    return value


def _num(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, list | tuple):
        return "(" + ", ".join(_num(v) for v in value) + ")"
    if isinstance(value, float):
        # 1e-05 -> 1e-5, as the paper writes it
        return f"{value:g}".replace("e-0", "e-").replace("e+0", "e+")
    return str(value)


# label, paper's value as text, dotted config field(s), the paper's value in config units,
# and how to show ours
_PAPER_ROWS: list[tuple[str, str, str, Any, Callable[[Any], str]]] = [
    ("bandwidth W per SA", "5 MHz", "channel.bandwidth_hz", 5e6, lambda v: f"{v / 1e6:g} MHz"),
    ("noise power over W", "-11.5 dBm", "channel.noise_power_dbm", -11.5, lambda v: f"{v:g} dBm"),
    ("Rician factor G", "15 dB", "channel.rician_factor_db", 15.0, lambda v: f"{v:g} dB"),
    ("outage probability eps", "1e-5", "channel.outage_probability", 1e-5, _num),
    ("max. latency tau_max", "5 ms", "channel.max_latency_s", 5e-3, lambda v: f"{v * 1e3:g} ms"),
    ("packet size D", "1024 bits", "channel.packet_bits", 1024, lambda v: f"{v:g} bits"),
    ("system parameter Gamma", "1", "channel.system_gain", 1.0, _num),
    ("DT requirement xi^2 (pos, vel)", "(0.01, 0.001)", "twin.dt_requirement", [0.01, 0.001], _num),
    ("max. connections C", "10", "twin.max_sensors", 10, _num),
    ("max. distance d_max", "20 m", "network.max_distance", 20.0, lambda v: f"{v:g} m"),
    ("learning rate (actor and critic)", "1e-3", "ppo.learning_rate", 1e-3, _num),
    ("reward cost weight kappa", "5e-6 (Sec. V)", "agent.kappa", 5e-6, _num),
]

CALIBRATED = "calibrated (docs/calibration)"
"""The source of the values fitted to the paper's baseline figures (issue 10)."""

# label, dotted config field(s), how to show ours
_CHOSEN_ROWS: list[tuple[str, str, tuple[str, ...], Callable[[list[Any]], str], str]] = [
    (
        "SAs M (per feature)",
        "not given",
        ("network.sensors_per_feature", "network.sensors"),
        lambda v: (
            f"{len(v[1])} listed SAs"
            if v[1]
            else f"{sum(v[0])} {_num(v[0])}, H = unit rows (pos [1, 0], vel [0, 1])"
        ),
        CALIBRATED,
    ),
    (
        "SA placement",
        "random within d_max (Sec. V)",
        ("network.min_distance", "network.max_distance", "network.layout_seed"),
        lambda v: f"uniform over the disc, {_num(v[0])} m to {_num(v[1])} m; layout seed {v[2]}",
        "chosen (docs/design.md)",
    ),
    (
        "path-loss exponent alpha",
        "not given",
        ("channel.path_loss_exponent",),
        lambda v: _num(v[0]),
        CALIBRATED,
    ),
    (
        "SA noise std ranges (pos, vel); weight of distance w",
        "not given",
        ("network.noise_std_range", "network.noise_distance_weight"),
        lambda v: (
            " and ".join(f"[{_num(a)}, {_num(b)}]" for a, b in (v[0] or []))
            + f"; low + (high - low)((1 - w) u + w r), r the normalized distance, w = {_num(v[1])}"
        ),
        CALIBRATED,
    ),
    (
        "process noise C_u",
        "not given (generally not diagonal)",
        ("plant.process_noise_cov", "plant.process_noise_scale"),
        lambda v: f"{_num(v[1])}^2 x {_num(v[0])}",
        CALIBRATED + " by a rule",
    ),
    (
        "initial belief (mean; variance)",
        "not given",
        ("twin.initial_mean", "twin.initial_variance"),
        lambda v: f"{_num(v[0])}; {_num(v[1])}",
        "chosen (docs/design.md)",
    ),
    (
        "eta range (log-scale map)",
        "not given",
        ("agent.eta_min", "agent.eta_max"),
        lambda v: f"[{_num(v[0])}, {_num(v[1])}]",
        "chosen (docs/design.md)",
    ),
    (
        "Lemma 1 inverse Marcum Q",
        "Azari's approximation",
        ("channel.power_method",),
        lambda v: "exact (scipy ncx2)" if v[0] == "exact" else f"{v[0]}",
        "chosen (docs/design.md: exact by default, Azari as an option)",
    ),
    (
        "PPO (timesteps, envs, n_steps, batch, epochs)",
        "not given",
        ("ppo.total_timesteps", "ppo.n_envs", "ppo.n_steps", "ppo.batch_size", "ppo.n_epochs"),
        lambda v: ", ".join(_num(x) for x in v),
        "chosen (rl-baselines3-zoo's block, tuned; configs/paper.toml)",
    ),
    (
        "episode limit",
        "not given",
        ("plant.max_episode_steps",),
        lambda v: f"{_num(v[0])} QIs",
        "gymnasium source (TimeLimit of MountainCarContinuous-v0)",
    ),
]


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0)
    return a == b


def parameters_table(config: Mapping[str, Any], runs: int | None) -> list[str]:
    """Markdown table lines: each parameter, the paper's value, ours and where ours comes from."""
    default = load_config().to_dict()
    rows = []
    for label, paper_text, field, paper_value, show in _PAPER_ROWS:
        ours = _get(config, field)
        if ours is None:
            rows.append([label, paper_text, "n/a", "not in this config"])
            continue
        if _same(ours, paper_value):
            source = "paper"
        elif _same(ours, _get(default, field)):
            source = (
                f"chosen (docs/design.md, configs/paper.toml; the paper's {paper_text} differs)"
            )
        else:
            source = f"override (the paper's is {paper_text})"
        rows.append([label, paper_text, show(ours), source])
    rows.append(
        [
            "Monte Carlo runs",
            "1000 (Sec. V)",
            _num(runs),
            "paper" if runs == 1000 else "chosen for this run (the paper's is 1000)",
        ]
    )
    rows.append(
        [
            "carrier frequency f_c",
            "2.4 GHz",
            "not modelled",
            "paper; it enters Lemma 1 only through Gamma = 1",
        ]
    )
    if _get(config, "plant.name") == "mountain_car":
        rows.append(
            [
                "plant (varphi, vartheta)",
                "MountainCarContinuous-v0 (0.0025, 0.0015)",
                "MountainCarContinuous-v0 (0.0025, 0.0015)",
                "paper; gymnasium source",
            ]
        )
    for label, paper_text, fields, show, chosen in _CHOSEN_ROWS:
        values = [_get(config, f) for f in fields]
        defaults = [_get(default, f) for f in fields]
        try:
            text = show(values)
        except (TypeError, ValueError, IndexError):
            text = "n/a"
        if all(_same(v, d) for v, d in zip(values, defaults, strict=True)):
            source = chosen
        else:
            source = f"override (default: {show(defaults)})"
        rows.append([label, paper_text, text, source])
    return table(["parameter", "paper", "ours", "source"], rows)
