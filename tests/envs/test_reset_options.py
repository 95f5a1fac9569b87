"""``reset(options=...)``: the envs take no option, and refuse one instead of ignoring it
(issue 18), an initial state (NaN or not) included; None and {} start an episode as ever."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from reverb_twin.envs import ENV_ID, TwinEnv, TwinVectorEnv

REFUSED = [
    ({"initial_state": [np.nan, 0.0]}, "unknown option 'initial_state'"),
    ({"state": [-0.5, 0.0], "low": -0.6}, "unknown option 'low', 'state'"),
    ({"": 1}, "unknown option ''"),
    ([("state", 1)], "options must be a dict or None"),
    ("state", "options must be a dict or None"),
]


def _envs():
    return {
        "TwinEnv": TwinEnv("reverb"),
        "gym.make": gym.make(ENV_ID),
        "TwinVectorEnv": TwinVectorEnv(2, "reverb"),
    }


@pytest.mark.parametrize(("options", "says"), REFUSED)
def test_every_reset_option_is_refused_naming_it(options, says):
    for name, env in _envs().items():
        with pytest.raises(ValueError, match=f"^reset\\(options=.*{says}") as err:
            env.reset(seed=0, options=options)
        assert "\n" not in str(err.value), name


def test_no_option_and_an_empty_one_start_the_same_episode():
    for env in _envs().values():
        plain, _ = env.reset(seed=3)
        empty, _ = env.reset(seed=3, options={})
        np.testing.assert_array_equal(plain, empty)
