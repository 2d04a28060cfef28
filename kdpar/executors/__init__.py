"""Executors: every fan-out of a render goes through one ``map`` (see :mod:`.base`)."""
