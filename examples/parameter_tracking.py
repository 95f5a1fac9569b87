"""
Parameter tracking against the robust belief
============================================

On Mountain Car under the default mismatch, the true car's drag is drawn per episode,
c ~ U[0, 0.02]; the twin's model assumes c = 0.01. Two ways for the twin to live with that
(docs/tracking.md):

- ``robust``: the default config. Nominal c = 0.01 and an inflated Q = C_u + twin.model_error_cov.
- ``tracking``: an augmented-state EKF on [position, velocity, c] (twin.tracked_parameters =
  ["drag"]), c's belief starting at N(0.01, 0.02^2 / 12), the variance of the world's draw, and
  Q = C_u: the drag's uncertainty is in the parameter, not in an inflated process noise.

Both run the same episodes (same seed, same runs) of the Error-based scheme, driven by the
energy-pumping heuristic, so that no trained policy is needed. Per QI the script tallies the
position and velocity RMSE of the belief and its NEES, e^T Psi^-1 e (about K = 2 for a consistent
filter), and it draws the drag estimate of a few episodes against their true drag. The gallery
runs 100 episodes; docs/tracking.md's figure is from::

    python examples/parameter_tracking.py --runs 200 --seed 1000 --figure docs/figures/tracking.png
"""

# %%
# The two beliefs, and how one episode batch is run
# -------------------------------------------------
# ``run_episodes`` steps a :class:`~reverb_twin.core.engine.TwinEngine` of R episodes side by
# side and keeps, per run and QI, the estimation error, the NEES and the drag estimate.

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from reverb_twin.agents import EnergyPumpingController
from reverb_twin.core.config.schema import Config
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.loading import load_config
from reverb_twin.core.random_streams import EpisodeStreams
from reverb_twin.simulation.montecarlo import run_generator

WALL = -1.19  # within 0.01 of the left wall (the noise may lift a clipped position off it)
PRIOR_VARIANCE = 0.02**2 / 12  # Var(c) of the world's U[0, 0.02]
OPTIONS = {
    "robust": {},
    "tracking": {
        "twin.tracked_parameters": ["drag"],
        "twin.parameter_variance": {"drag": PRIOR_VARIANCE},
        "twin.model_error_cov": None,
    },
}


def run_episodes(config: Config, scheme: str, runs: int, seed: int) -> dict[str, np.ndarray]:
    """``runs`` episodes side by side; per run and QI (NaN after the episode ended): the
    estimation error (R, T, K), the NEES (R, T), the drag estimate and its std (R, T), and per
    run the true drag (R,), the steps and the SAs read."""
    engine = TwinEngine(config, scheme, runs)
    controller = EnergyPumpingController(scheme, config)
    streams = EpisodeStreams([run_generator(seed, r) for r in range(runs)])
    observation = engine.reset(np.arange(runs), streams)
    t_max, k = engine.max_steps, engine.k
    error = np.full((runs, t_max, k), np.nan)
    nees = np.full((runs, t_max), np.nan)
    drag = np.full((runs, t_max), np.nan)
    drag_std = np.full((runs, t_max), np.nan)
    read = np.zeros(runs)
    wall = np.full(runs, t_max)  # the first QI at the left wall, where v' = 0 (a jump)
    active = np.arange(runs)
    tracked = config.twin.tracked_parameters
    while active.size:
        out = engine.step(controller.act(observation), streams[active], index=active)
        t = engine.steps[active] - 1
        e = out.info["true_state"] - out.info["belief_mean"]
        error[active, t] = e
        cov = engine.twin.cov[active]
        nees[active, t] = np.einsum("bk,bk->b", e, np.linalg.solve(cov, e[..., None])[..., 0])
        if "drag" in tracked:
            j = tracked.index("drag")
            drag[active, t] = engine.twin.parameter_mean[active, j]
            drag_std[active, t] = np.sqrt(engine.twin.joint_cov[active, k + j, k + j])
        else:
            drag[active, t] = engine.twin.plant.drag
        read[active] += out.info["mask"].sum(axis=1)
        at_wall = out.info["true_state"][:, 0] < WALL
        wall[active] = np.where(at_wall, np.minimum(wall[active], t), wall[active])
        done = out.terminated | out.truncated
        observation = out.observation[~done]
        active = active[~done]
    steps = np.isfinite(nees).sum(axis=1)
    true_drag = engine.true_parameters["drag"]
    return dict(
        error=error,
        nees=nees,
        drag=drag,
        drag_std=drag_std,
        true_drag=true_drag,
        steps=steps,
        sensors_per_qi=read / steps,
        wall=wall,
    )


def per_qi(result: dict[str, np.ndarray], min_runs: int) -> dict[str, np.ndarray]:
    """Across runs, per QI while at least ``min_runs`` runs go on: RMSE per feature, mean NEES."""
    alive = np.isfinite(result["nees"]).sum(axis=0)
    t = int(np.flatnonzero(alive >= min_runs).max(initial=-1)) + 1
    rmse = np.sqrt(np.nanmean(result["error"][:, :t] ** 2, axis=0))
    return dict(rmse=rmse, nees=np.nanmean(result["nees"][:, :t], axis=0))


def summary(result: dict[str, np.ndarray]) -> dict[str, float]:
    """The figures docs/tracking.md quotes: over runs (each run's RMSE over its QIs first), and
    the per-QI curves of the figure averaged over windows of QIs (the left wall is near 73)."""
    episode_rmse = np.sqrt(np.nanmean(result["error"] ** 2, axis=1))  # (R, K)
    last = result["steps"] - 1
    final_drag = result["drag"][np.arange(len(last)), last]
    curve = per_qi(result, max(1, len(last) // 5))  # as the figure draws it
    windows = {f"nees_qi_{a + 1}_{b}": (a, b) for a, b in ((0, 45), (45, 68), (68, 80))}
    return {
        "first_wall_qi_median": float(np.median(result["wall"] + 1)),
        **{name: float(curve["nees"][a:b].mean()) for name, (a, b) in windows.items()},
        "nees_qi_81_end": float(curve["nees"][80:].mean()),
        "rmse_position_qi_81_end": float(curve["rmse"][80:, 0].mean()),
        "steps": float(result["steps"].mean()),
        "sensors_per_qi": float(result["sensors_per_qi"].mean()),
        "mrmse_position": float(episode_rmse[:, 0].mean()),
        "mrmse_velocity": float(episode_rmse[:, 1].mean()),
        "nees": float(np.nanmean(result["nees"])),
        "nees_median": float(np.nanmedian(result["nees"])),
        "final_drag_abs_error": float(np.abs(final_drag - result["true_drag"]).mean()),
    }


def draw(results: dict[str, dict[str, np.ndarray]], shown: int) -> plt.Figure:
    """(a) the drag estimate of ``shown`` episodes against their true drag; (b), (c) the
    position and velocity RMSE per QI; (d) the NEES per QI, against K = 2."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True)
    tracking = results["tracking"]
    ax = axes[0, 0]
    for i, color in zip(range(shown), plt.cm.tab10.colors, strict=False):
        steps = int(tracking["steps"][i])
        qi = np.arange(1, steps + 1)
        mean, std = tracking["drag"][i, :steps], tracking["drag_std"][i, :steps]
        ax.plot(qi, mean, color=color)
        ax.fill_between(qi, mean - 2 * std, mean + 2 * std, color=color, alpha=0.15)
        ax.axhline(tracking["true_drag"][i], color=color, linestyle="--", linewidth=1)
    ax.axhline(0.01, color="black", linestyle=":", label="robust belief's c = 0.01")
    ax.set(xlabel="QI", ylabel="drag c", title="(a) drag estimate (±2σ) and true drag (dashed)")
    ax.legend(loc="upper right")
    styles = {"robust": ("tab:gray", "robust belief"), "tracking": ("tab:blue", "drag tracking")}
    min_runs = max(1, len(tracking["steps"]) // 5)
    curves = {name: per_qi(result, min_runs) for name, result in results.items()}
    for name, curve in curves.items():
        color, label = styles[name]
        qi = np.arange(1, len(curve["nees"]) + 1)
        axes[0, 1].plot(qi, curve["rmse"][:, 0], color=color, label=label)
        axes[1, 0].plot(qi, curve["rmse"][:, 1], color=color, label=label)
        axes[1, 1].plot(qi, curve["nees"], color=color, label=label)
    axes[1, 1].axhline(2.0, color="black", linestyle=":", label="K = 2 (consistent)")
    axes[1, 1].set_yscale("log")
    titles = ("(b) position RMSE [m]", "(c) velocity RMSE [m/QI]", "(d) NEES (mean over runs)")
    for ax, title in zip((axes[0, 1], axes[1, 0], axes[1, 1]), titles, strict=True):
        ax.set(xlabel="QI", title=title)
        ax.legend()
    fig.suptitle(f"energy-pumping heuristic; per QI while >= {min_runs} runs go on")
    return fig


# %%
# Run both
# --------

parser = argparse.ArgumentParser(description="Parameter tracking against the robust belief.")
parser.add_argument("--runs", type=int, default=100)
parser.add_argument("--seed", type=int, default=1000)
parser.add_argument("--scheme", default="error")
parser.add_argument("--shown", type=int, default=5, help="episodes drawn in panel (a)")
parser.add_argument("--figure", type=Path, default=None, help="also save the figure here")
args = parser.parse_args()
results = {
    name: run_episodes(load_config(overrides=overrides), args.scheme, args.runs, args.seed)
    for name, overrides in OPTIONS.items()
}
print(f"{args.scheme}, {args.runs} runs, seed {args.seed}")
summaries = {name: summary(result) for name, result in results.items()}
for name, figures in summaries.items():
    print(name, {key: round(value, 6) for key, value in figures.items()})

# %%
# The figure
# ----------
# (a) tracking's drag estimate converges on each episode's own drag within a few dozen QIs;
# (b)-(d) with it the position and velocity errors shrink, and the NEES stays near K = 2 until
# the car hits the left wall (about QI 73), where v' = 0 is a jump no EKF predicts.

fig = draw(results, args.shown)
if args.figure is not None:
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=120)
    print(f"figure: {args.figure}")
plt.show()

# %%
# The key result: tracking ends with a drag estimate four times closer to the true drag than
# the robust belief's fixed 0.01, and a smaller position error.

robust, tracking = summaries["robust"], summaries["tracking"]
assert tracking["final_drag_abs_error"] < robust["final_drag_abs_error"] / 2
assert tracking["mrmse_position"] < robust["mrmse_position"]
