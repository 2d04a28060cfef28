"""``kdpar sweep``: the grid, results.csv parsed back, resuming, the cached reference, the
report (plots, summary winners) and user errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from kdpar.check import scene_key
from kdpar.config import load_config
from kdpar.errors import UserError
from kdpar.io.exr import read_exr
from kdpar.metrics import relmse
from kdpar.sweep import COLUMNS, parse_vary, read_csv, run_sweep
from kdpar.sweep_report import Point, interpolate, pareto, winners
from oracles.functions import FunctionOracle
from tests.cli_util import run_cli
from tests.test_check_cli import noexact_oracle  # noqa: F401 (a fixture)

CONFIG = """\
oracle: {type: function, name: edge}
image: {width: 16, height: 12}
samples: {spp: 2}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: out}
seed: 5
"""


@pytest.fixture
def cfg_path(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(CONFIG)
    return p


def test_results_csv_parses_back(cfg_path, tmp_path):
    code, _, err = run_cli("sweep", str(cfg_path), "--vary", "sampler.type=random,sobol",
                           "--vary", "samples.spp=1,4", "--vary", "image.height=16",
                           "--seeds", "2", "-o", str(tmp_path / "sw"), "--cache",
                           str(tmp_path / "cache"))
    assert code == 0, err
    assert "[8/8]" in err
    rows = read_csv(tmp_path / "sw" / "results.csv")
    assert list(rows[0]) == ["sampler.type", "samples.spp", "image.height", *COLUMNS]
    assert len(rows) == 8
    assert {(r["sampler.type"], r["samples.spp"], r["seed"]) for r in rows} == {
        (s, n, k) for s in ("random", "sobol") for n in ("1", "4") for k in ("5", "6")}
    for r in rows:
        assert r["image.height"] == "16"
        assert int(r["samples"]) == 16 * 16 * int(r["samples.spp"])
        assert float(r["wall_s"]) > 0 and float(r["peak_rss_mb"]) > 10
        assert 0 < float(r["relmse"]) < 1 and float(r["psnr"]) > 0
        assert 0 <= float(r["flip"]) < 1 and float(r["mse"]) > 0
    # the metric is the run's image against the exact image
    run_dirs = sorted((tmp_path / "sw" / "runs").iterdir())
    assert len(run_dirs) == 8
    info = json.loads((run_dirs[0] / "run.json").read_text())
    rgb, _, _ = read_exr(run_dirs[0] / "image.exr")
    cfg = load_config(cfg_path, [("sampler.type", info["values"]["sampler.type"]),
                                 ("samples.spp", int(info["values"]["samples.spp"])),
                                 ("image.height", 16)], seed=info["seed"])
    from kdpar.worker import build_oracle
    exact = build_oracle(cfg).exact_image(16, 16)
    assert math.isclose(relmse(np.asarray(rgb, np.float64), exact), info["metrics"]["relmse"],
                        rel_tol=1e-5)
    summary = (tmp_path / "sw" / "summary.md").read_text()
    assert "## Winner at equal samples" in summary and "## Winner at equal time" in summary
    assert "| 4 | sobol |" in summary  # sobol beats random on the edge at 4 spp
    for png in ("error_vs_spp.png", "error_vs_time.png", "crops.png"):
        assert (tmp_path / "sw" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rerun_reuses_finished_runs(cfg_path, tmp_path):
    out = tmp_path / "sw"
    seen = []
    first = run_sweep(cfg_path, ["samples.spp=1,2"], out, cache=tmp_path / "c")
    assert [r.reused for r in first.results] == [False, False]
    before = (out / "results.csv").read_text()
    run_sweep(cfg_path, ["samples.spp=1,2,4"], out, cache=tmp_path / "c",
              progress=lambda i, n, run, res: seen.append((run.values["samples.spp"],
                                                             res.reused)))
    assert sorted(seen) == [("1", True), ("2", True), ("4", False)]
    rows = read_csv(out / "results.csv")
    assert [r["samples.spp"] for r in rows] == ["1", "2", "4"]
    assert (out / "results.csv").read_text().startswith(before.splitlines()[0])
    assert rows[0]["wall_s"] == before.splitlines()[1].split(",")[3]


@pytest.mark.usefixtures("noexact_oracle")
def test_reference_is_rendered_once_and_cached_by_scene_key(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(CONFIG.replace("type: function", "type: test_noexact"))
    made = []
    a = run_sweep(p, ["sampler.type=sobol,pixel_adaptive", "samples.spp=2,8"], tmp_path / "a",
                  seeds=2, reference_spp=64, cache=tmp_path / "cache",
                  on_reference=made.append)
    assert len(made) == 1  # one reference for every sampler, spp and seed
    cfg = load_config(p)
    cached = tmp_path / "cache" / f"{scene_key(cfg)}-64.exr"
    assert made == [str(cached)] and cached.is_file()
    assert all(r.metrics["relmse"] is not None for r in a.results)
    b = run_sweep(p, ["sampler.type=random"], tmp_path / "b", reference_spp=64,
                  cache=tmp_path / "cache", on_reference=made.append)
    assert len(made) == 1 and b.results[0].metrics["relmse"] > 0
    # the reference is a real estimate of the edge: close to the exact image
    rgb, _, header = read_exr(cached)
    exact = FunctionOracle(cfg.oracle, 16, 12).exact_image(16, 12)
    assert np.abs(rgb - exact).max() < 0.1 and header["kdpar:scene_key"] == scene_key(cfg)


def test_given_reference_of_another_size_is_a_user_error(cfg_path, tmp_path):
    from kdpar.io.exr import write_exr

    ref = tmp_path / "ref.exr"
    write_exr(ref, np.zeros((5, 5, 3)))
    code, _, err = run_cli("sweep", str(cfg_path), "--vary", "samples.spp=1",
                           "--reference", str(ref), "-o", str(tmp_path / "sw"))
    assert code == 2 and "reference is 5x5" in err


@pytest.mark.parametrize(("vary", "message"), [
    ("samples.spp", "expected KEY=V1,V2"),
    ("samples.spp=1,,2", "expected KEY=V1,V2"),
    ("seed=1,2", "--seeds"),
    ("sampler.type=sobol,nosuch", "unknown sampler type 'nosuch'"),
    ("samples.spp=0", "samples.spp"),
])
def test_bad_grid_fails_before_rendering(cfg_path, tmp_path, vary, message):
    code, _, err = run_cli("sweep", str(cfg_path), "--vary", vary, "-o", str(tmp_path / "sw"))
    assert code == 2 and message in err, err
    assert not (tmp_path / "sw" / "runs").exists()


def test_parse_vary_keeps_values_as_given():
    [a] = parse_vary(["sampler.rho=0.5,0.75"])
    assert a.raw == ("0.5", "0.75") and a.values == (0.5, 0.75)
    with pytest.raises(UserError, match="twice"):
        parse_vary(["samples.spp=1", "samples.spp=2"])


def _pt(line, spp, err, wall):
    return Point(line, spp, spp * 100.0, err, err, err, wall, wall, wall, 1.0, {}, 1)


def test_pareto_and_equal_time_winner():
    pts = [_pt("a", 1, 1.0, 1.0), _pt("a", 4, 0.25, 4.0), _pt("b", 1, 0.5, 2.0),
           _pt("b", 4, 0.05, 8.0)]
    assert [(p.line, p.spp) for p in pareto(pts, "wall")] == [("a", 1), ("b", 1), ("a", 4),
                                                               ("b", 4)]
    assert [(p.line, p.spp) for p in pareto(pts, "spp")] == [("b", 1), ("b", 4)]
    # b at 4 s, log-log between (2 s, 0.5) and (8 s, 0.05): 0.5 * 0.1^0.5
    assert math.isclose(interpolate([p for p in pts if p.line == "b"], 4.0),
                        0.5 * 0.1 ** 0.5)
    assert interpolate([p for p in pts if p.line == "b"], 1.0) is None
    eq_samples, eq_time = winners(pts, higher_better=False)
    assert eq_samples[0].startswith("| 1 | b |") and eq_samples[1].startswith("| 4 | b |")
    assert eq_time[0].startswith("| 1.5 | a |")  # b has not rendered anything by 1.5 s


def test_a_sweep_tells_the_fork_server_every_pooled_sampler_before_rendering(cfg_path,
                                                                            tmp_path,
                                                                            monkeypatch):
    """Runs on the process pool name their sampler types and presets to the fork server
    (which loads their kernels once for every worker), once, before the first render;
    serial runs name none."""
    from kdpar import sweep
    from kdpar.executors import fork_server

    told = []
    monkeypatch.setattr(fork_server, "start", lambda sampler=None: told.append(sampler))
    monkeypatch.setattr(sweep, "_render_run", lambda *a: (_ for _ in ()).throw(
        UserError("not rendered", None, None)))
    run_sweep(cfg_path, ["sampler.type=sobol,kdpar", "executor.type=process"],
              tmp_path / "a", cache=tmp_path / "c")
    assert told == ["kdpar:default,sobol"]
    told.clear()
    run_sweep(cfg_path, ["sampler.type=sobol,kdpar"], tmp_path / "b", cache=tmp_path / "c")
    assert told == []
