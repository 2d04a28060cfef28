"""The pytest collector (:mod:`kdpar.pytest_plugin`) and the coverage of ``configs/``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from kdpar.check import load_target
from kdpar.io.exr import read_exr
from kdpar.pytest_plugin import has_regression_block
from tests.check_util import ROOT, copy_config

CONFIGS = sorted((ROOT / "configs").rglob("*.yaml"))


def run_pytest(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "pytest", "-p", "kdpar.pytest_plugin", "-p", "no:cacheprovider",
           "-q", *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300)


def test_every_bundled_config_has_a_regression_block_and_a_small_reference():
    assert len(CONFIGS) >= 8
    for path in CONFIGS:
        raw = yaml.safe_load(path.read_text())
        assert "regression" in raw, f"{path} has no regression block"
        target = load_target(path)
        reg, cfg = target.regression, target.config
        assert reg.reference.is_file(), f"{path}: run kdpar check {path} --update"
        assert reg.reference.is_relative_to(ROOT / "configs" / "refs"), path
        assert reg.reference.stat().st_size < 256 * 1024, path
        assert cfg.image.width * cfg.image.height <= 96 * 96, f"{path}: reduce the check"
        if reg.reference.suffix == ".exr":
            rgb = read_exr(reg.reference)[0]
            assert rgb.shape == (cfg.image.height, cfg.image.width, 3), path


def test_collector_collects_every_bundled_config(tmp_path):
    res = run_pytest("--collect-only", "-o", "kdpar_configs=configs", "configs", cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    collected = [ln.split("::")[0] for ln in res.stdout.splitlines() if "::regression" in ln]
    want = [str(p.relative_to(ROOT)) for p in CONFIGS if has_regression_block(p)]
    assert sorted(collected) == sorted(want) and len(want) == len(CONFIGS)


def test_collector_item_reports_metric_bound_and_images(tmp_path):
    good = copy_config("functions/edge.yaml", tmp_path / "configs" / "good")
    copy_config("functions/edge.yaml", tmp_path / "configs" / "moved",
                oracle__offset=0.5 + 1 / 64)
    missing = copy_config("functions/disc.yaml", tmp_path / "configs" / "missing",
                          copy_reference=False)
    # a YAML file without a regression block is not a test
    (tmp_path / "configs" / "other.yaml").write_text("just: data\n")
    # nor is a config outside the folders of kdpar_configs
    elsewhere = copy_config("functions/edge.yaml", tmp_path / "elsewhere")
    ini = tmp_path / "pytest.ini"
    ini.write_text("[pytest]\nkdpar_configs = configs\n")
    res = run_pytest("configs", "elsewhere", f"--basetemp={tmp_path / 'bt'}", "-rf", "-v",
                     cwd=tmp_path)
    out = res.stdout
    assert res.returncode == 1, out + res.stderr
    assert "2 failed, 1 passed" in out
    assert "elsewhere" not in out and str(elsewhere) not in out
    # the moved edge: metric, value over its bound, where the images are
    moved = [ln for ln in out.splitlines() if ln.startswith("FAIL  ") and "moved" in ln]
    assert len(moved) == 1 and "relmse" in moved[0] and "> max 1.4e-05" in moved[0]
    assert "the reference was made for another scene" in moved[0]
    # the failure section (with CI set, pytest repeats whole messages in the summary)
    report = out.split("short test summary")[0]
    rendered = [ln.split("rendered:")[1].strip() for ln in report.splitlines()
                if ln.strip().startswith("rendered:")]
    assert len(rendered) == 1
    assert Path(rendered[0]).is_file() and Path(rendered[0]).is_relative_to(tmp_path / "bt")
    assert (Path(rendered[0]).parent / "reference.png").is_file()
    assert f"reference: {tmp_path / 'configs/moved/refs/edge_64.exr'}" in out
    # the missing reference: the command that makes it
    assert f"kdpar check {missing} --update" in out
    assert str(good) not in out.split("short test summary")[-1]
