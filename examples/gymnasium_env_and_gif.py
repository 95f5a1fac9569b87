"""
The Gymnasium env with Stable-Baselines3, and an episode as a GIF
=================================================================

The twin is a Gymnasium environment: the agent observes the DT's belief (never the true state),
acts on the plant and, under REVERB, asks for accuracy eta per feature. Importing
``reverb_twin.envs`` registers one ID per plant; from a fresh interpreter name the module in
the ID, as below. ``render_mode="rgb_array"`` draws the true state, the belief (mean +- 2 std)
and the SAs scheduled this QI, so Gymnasium's ``RecordVideo`` works, and so does a GIF.
"""

# %%
# The env
# -------

import tempfile
from pathlib import Path

import gymnasium
import imageio.v3 as iio
import matplotlib.pyplot as plt
import numpy as np
from gymnasium.utils.env_checker import check_env
from stable_baselines3 import PPO

from reverb_twin.agents import load_policy, shipped_policy_path

env = gymnasium.make(
    "reverb_twin.envs:reverb_twin/MountainCarTwin-v0", scheme="reverb", render_mode="rgb_array"
)
check_env(env.unwrapped, skip_render_check=True)
print("observation:", env.observation_space)  # belief mean and std per feature, scaled
print("action:", env.action_space)  # push, then one eta per feature, in [-1, 1]

# %%
# Stable-Baselines3 on it
# -----------------------
# Any SB3 algorithm trains on the env as it is. A few hundred timesteps take seconds and
# teach little (``reverb-twin train`` trains with gSDE and VecNormalize on the native batched
# env, ``reverb_twin.envs.TwinVecEnv``, for 20k-60k timesteps).

model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=1, seed=0, verbose=0)
model.learn(total_timesteps=512)
action, _ = model.predict(env.observation_space.sample(), deterministic=True)
assert env.action_space.contains(action)

# %%
# A rendered episode
# ------------------
# The shipped REVERB policy (training seed 0) drives one episode. A plant may draw its own
# picture of the state on top of each frame (a ``draw(ax, state, belief_mean)`` method,
# :mod:`reverb_twin.envs.render`); here we give Mountain Car one: the hill y = sin(3x), the
# true car (black) and where the DT believes it is (blue).

config = env.unwrapped.config
policy = load_policy(shipped_policy_path("reverb"), config, "reverb")
hill = np.linspace(-1.2, 0.6, 200)


def draw_car(ax, state: np.ndarray, belief_mean: np.ndarray) -> None:
    ax.plot(hill, np.sin(3 * hill), color="0.5")
    ax.plot(state[0], np.sin(3 * state[0]), "s", color="black", markersize=10, label="car")
    ax.plot(belief_mean[0], np.sin(3 * belief_mean[0]), "o", color="tab:blue", label="belief")
    ax.axvline(0.45, color="tab:green", linestyle="--", linewidth=1)
    ax.set(xlim=(-1.2, 0.6), ylim=(-1.2, 1.2), yticks=[])
    ax.legend(loc="upper left", fontsize=7)


env.unwrapped.engine.plant.draw = draw_car
observation, _ = env.reset(seed=3)
frames, read, done = [env.render()], 0, False
while not done:
    observation, _, terminated, truncated, info = env.step(policy.act(observation)[0])
    read += int(info["mask"].sum())
    done = terminated or truncated
    if env.unwrapped.engine.steps[0] % 6 == 0 or done:
        frames.append(env.render())
print(f"{len(frames)} frames of {int(env.unwrapped.engine.steps[0])} QIs; {read} SA readings")

# %%
# The GIF
# -------
# imageio writes the frames as an animated GIF (here to a temporary folder; pass your own
# path). Below, a few of its frames: the car, the belief band around the true state, and the
# SAs read (orange) as the car nears the goal.

gif = Path(tempfile.mkdtemp(prefix="reverb-gif-")) / "reverb_episode.gif"
iio.imwrite(gif, np.stack(frames), duration=100, loop=0)
written = iio.imread(gif)
print(gif, written.shape)

shown = np.linspace(0, len(frames) - 1, 4).round().astype(int)
fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
for ax, i in zip(axes.flat, shown, strict=True):
    ax.imshow(frames[i])
    ax.set_axis_off()
plt.show()

# %%
# The key result: the episode reached the goal, and the GIF holds every frame.

assert terminated
assert written.shape[0] == len(frames) and written.shape[1:3] == frames[0].shape[:2]
