"""The core of REVERB: plants, sensors and channel, the EKF, the schedulers, the scheme
registry, the twin and the batched engine. numpy and scipy only: no I/O beyond reading
config files, no torch, no matplotlib."""
