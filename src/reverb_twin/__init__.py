"""reverb-twin: REVERB, a digital twin that controls a plant with PPO and schedules wireless
sensors by value of information (Bui, Pandey, de Sant Ana and Popovski).

The package is layered; each layer imports only the ones below it (docs/design.md, 'Layers'):
``cli`` > ``studies`` > ``reporting`` > ``simulation`` > ``agents`` > ``results`` > ``stats`` >
``envs`` > ``core`` > ``plugins``.
"""

from reverb_twin import _moved

__version__ = "0.2.0.dev0"

_moved.install()
