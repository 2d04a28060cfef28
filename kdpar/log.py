"""The package logger. The library never prints; the CLI attaches a stderr handler."""

from __future__ import annotations

import logging

logger = logging.getLogger("kdpar")
logger.addHandler(logging.NullHandler())
