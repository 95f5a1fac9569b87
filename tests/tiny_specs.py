"""The tiny study specs the tests share: the heuristic controller on 30-QI episodes, a few
runs, so that a sweep or a calibration finishes in seconds. Text, so that a test can change a
line (``.replace``) or put keys before it (TOML puts a key after a table header in that
table)."""

SWEEP_SPEC = """\
schemes = ["error"]
seeds = [0]
runs = 4
controller = "heuristic"
[set]
"plant.max_episode_steps" = 30
[grid]
"channel.path_loss_exponent" = [2.0, 3.0]
"""


def calibration_spec(trials: int = 2) -> str:
    """A calibration of channel.path_loss_exponent in [2, 4] to Error-based's power, ``trials``
    trials (the first at random), no sensitivity scan."""
    return f"""\
controller = "heuristic"
runs = 2
eval_seed = 7
trials = {trials}
startup_trials = 1
sensitivity_points = 0
[set]
"plant.max_episode_steps" = 30
[parameters."channel.path_loss_exponent"]
low = 2.0
high = 4.0
[[targets]]
scheme = "error"
metric = "power_sum_w"
value = 2.0
"""


CALIBRATION_SPEC = calibration_spec()
