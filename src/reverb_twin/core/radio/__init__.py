"""The radio side: the sensing agents (SAs) and the channel to the access point (AP)."""
