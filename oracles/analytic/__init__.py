"""``oracle: {type: analytic}``: the embedded numba ray tracer (see :mod:`.oracle`)."""

from kdpar.registry import Plugin
from oracles.analytic.oracle import AnalyticOracle, AnalyticParams, factory, referenced_files

PLUGIN = Plugin("analytic", AnalyticParams, factory, referenced_files=referenced_files)

__all__ = ["PLUGIN", "AnalyticOracle", "AnalyticParams"]
