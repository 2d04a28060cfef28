"""Samplers: a sampler plans independent tasks and runs each one against an oracle.

See :mod:`kdpar.samplers.base` for the protocol.
"""
