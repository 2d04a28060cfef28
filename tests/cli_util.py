"""Run the kdpar CLI in-process and capture exit code, stdout and stderr."""

from __future__ import annotations

import contextlib
import io
import logging

from kdpar.cli import main
from kdpar.log import logger


def run_cli(*args: str) -> tuple[int, str, str]:
    """``kdpar ARGS...`` through :func:`kdpar.cli.main`: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    code = None
    handlers = list(logger.handlers)
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        finally:
            for h in list(logger.handlers):
                if h not in handlers:
                    logger.removeHandler(h)
            logger.setLevel(logging.WARNING)
    return code, out.getvalue(), err.getvalue()
