"""A user's module, as a test fixture: importing it registers the scheme ``two_nearest``
(REVERB's eta action, but the two SAs nearest the AP every QI)."""

from reverb_twin.core.scheduling.baselines import cost_schedule
from reverb_twin.core.schemes import register_scheme
from reverb_twin.reporting.colors import set_scheme_color


def two_nearest(prior_cov, network, xi2_bar, max_sensors, rng=None):
    return cost_schedule(prior_cov, network, xi2_bar, min(2, max_sensors), rng)


register_scheme("two_nearest", two_nearest, requests_accuracy=True, display_name="Two nearest")
set_scheme_color("two_nearest", "k")
