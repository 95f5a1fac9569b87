"""A user's module, as a test fixture: it registers the scheme ``raising``, whose scheduler
divides by zero inside a run."""

from reverb_twin.core.schemes import register_scheme


def divide_by_zero(prior_cov, network, xi2_bar, max_sensors, rng=None):
    return 1 / 0


register_scheme("raising", divide_by_zero, display_name="Raising")
