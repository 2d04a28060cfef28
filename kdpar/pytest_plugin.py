"""A pytest plugin: every render config with a ``regression`` block becomes a test item.

=====================  =======  ==========================================================
ini option             default  meaning
=====================  =======  ==========================================================
``kdpar_configs``      (none)   folders (relative to the ini file) whose ``*.yaml`` /
                                ``*.yml`` configs with a ``regression`` block are
                                collected; the folders must also be collected (list
                                them in ``testpaths`` or on the command line)
=====================  =======  ==========================================================

Enable it with ``-p kdpar.pytest_plugin`` (kdpar's own ``pyproject.toml`` does, in
``addopts``). Each item runs :func:`kdpar.check.run_check` on the reduced render of its
config; a failure reports the metric, its value and bound, and where the rendered image
(with ``image.png`` and ``reference.png`` beside it) and the reference are, for inspection.
A missing reference fails with the ``kdpar check CONFIG --update`` command that makes it.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from kdpar.check import has_regression_block

INI_FOLDERS = "kdpar_configs"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addini(INI_FOLDERS, type="paths", default=[],
                  help="folders whose render configs with a 'regression' block are collected "
                       "as kdpar regression checks")


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    if file_path.suffix not in (".yaml", ".yml"):
        return None
    folders = [Path(f).resolve() for f in parent.config.getini(INI_FOLDERS)]
    resolved = file_path.resolve()
    if not any(resolved.is_relative_to(f) for f in folders):
        return None
    if not has_regression_block(file_path):
        return None
    return RegressionFile.from_parent(parent, path=file_path)


class RegressionFile(pytest.File):
    """A render config file: one item, its regression check."""

    def collect(self):
        yield RegressionItem.from_parent(self, name="regression")


class RegressionFailure(Exception):
    """A regression check did not pass (its report is the message)."""


class RegressionItem(pytest.Item):
    """The regression check of one config."""

    def _out_dir(self) -> Path:
        factory = getattr(self.config, "_tmp_path_factory", None)
        if factory is not None:
            return factory.mktemp(f"kdpar-check-{self.path.stem}", numbered=True)
        return Path(tempfile.mkdtemp(prefix=f"kdpar-check-{self.path.stem}-"))

    def runtest(self) -> None:
        from kdpar.check import load_target, run_check

        target = load_target(self.path)
        result = run_check(target, self._out_dir())
        self.user_properties.append(("kdpar_check", result.to_json()))
        if not result.passed:
            raise RegressionFailure(result.details())

    def repr_failure(self, excinfo, style=None):
        from kdpar.errors import UserError

        if isinstance(excinfo.value, RegressionFailure | UserError):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        return self.path, None, f"kdpar check {self.path.name}"
