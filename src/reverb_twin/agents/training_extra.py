"""The ``train`` extra: PyTorch and Stable-Baselines3, which training needs and nothing else.

A plain ``pip install reverb-twin`` acts with policy files in numpy
(:mod:`reverb_twin.agents.numpy_actor`); ``train``, ``reproduce --train``, a sweep with
``controller = "train"`` and TensorBoard logs need the extra. Each asks
:func:`require_training` first, so that a missing extra is one line naming it (the CLI's exit
2) before any work starts, never an ImportError deep inside.
"""

from __future__ import annotations

import importlib.util

TRAINING_PACKAGES = ("torch", "stable_baselines3")
INSTALL_TRAIN = "pip install 'reverb-twin[train]' -c constraints.txt"
"""How to install the extra (constraints.txt pins the CPU build of torch)."""


class MissingExtraError(ValueError):
    """An optional dependency a command needs is not installed."""


def require_training(what: str) -> None:
    """Refuse ``what`` (a command, say ``reverb-twin train``) with a :class:`MissingExtraError`
    naming the ``train`` extra when torch or SB3 cannot be imported. It looks for them without
    importing them (torch takes seconds to import; the training imports it when it starts)."""
    missing = [name for name in TRAINING_PACKAGES if importlib.util.find_spec(name) is None]
    if missing:
        raise MissingExtraError(
            f"{what} trains PPO, which needs the train extra ({' and '.join(missing)} not "
            f"installed): {INSTALL_TRAIN}"
        )
