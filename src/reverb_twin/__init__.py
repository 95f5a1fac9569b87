"""reverb-twin: REVERB, a digital twin that controls a plant with PPO and schedules wireless
sensors by value of information (Bui, Pandey, de Sant Ana and Popovski)."""

__version__ = "0.2.0.dev0"
