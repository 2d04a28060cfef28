"""The CLI contract: outputs, stats.json, overwrite protection, info, reference, exit codes,
sanitising of bad oracle samples; once through a real subprocess."""

from __future__ import annotations

import gc
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from kdpar import registry
from kdpar.cli import cli
from kdpar.config.models import PluginParams
from kdpar.io.exr import read_exr
from kdpar.oracle import OracleResult
from kdpar.reference import reference_config
from kdpar.render import RenderJob, render
from tests.cli_util import run_cli
from tests.helpers import function_config

CONFIG = """\
oracle: {type: function, name: moving_edge}
image: {width: 12, height: 8}
samples: {spp: 4}
sampler: {type: sobol}
executor: {type: serial}
output: {dir: out}
seed: 1
"""


@pytest.fixture
def cfg_path(tmp_path) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(CONFIG)
    return p


def test_render_leaves_the_collector_as_it_found_it(cfg_path, tmp_path, monkeypatch):
    # the render freezes what its start made (gc.freeze) while it runs, and unfreezes it,
    # on success and on Ctrl-C, so that an in-process caller collects it as before
    seen = []
    real_run = RenderJob.run

    def run(self, **kw):
        seen.append(gc.get_freeze_count())
        return real_run(self, **kw)

    monkeypatch.setattr("kdpar.render.RenderJob.run", run)
    assert gc.get_freeze_count() == 0
    code, _, err = run_cli("render", str(cfg_path), "--quiet")
    assert code == 0, err
    assert seen[0] > 0 and gc.get_freeze_count() == 0

    def interrupted(self, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr("kdpar.render.RenderJob.run", interrupted)
    code, _, _ = run_cli("render", str(cfg_path), "--quiet", "--force")
    assert code == 130 and gc.get_freeze_count() == 0


def test_render_writes_outputs_and_stats(cfg_path, tmp_path):
    code, out, err = run_cli("render", str(cfg_path))
    assert code == 0, err
    outdir = tmp_path / "out"
    for name in ("image.exr", "image.png", "stats.json"):
        assert (outdir / name).is_file()
    s = json.loads((outdir / "stats.json").read_text())
    assert s["samples"] == 12 * 8 * 4 == s["N_T"] == s["oracle_evaluations"]
    assert (s["width"], s["height"], s["spp"], s["seed"]) == (12, 8, 4, 1)
    assert s["dimensions"] == ["x", "y", "t"]
    assert s["sampler"] == "sobol" and s["oracle"] == "function"
    assert len(s["config_hash"]) == 64 and s["wall_s"] > 0 and s["peak_rss_mb"] > 10
    assert set(s["stages_s"]) >= {"plan", "tasks", "combine", "write"}
    assert s["reference"] == "exact" and 0 < s["metrics"]["relmse"] < 0.2
    rgb, chans, header = read_exr(outdir / "image.exr")
    assert rgb.shape == (8, 12, 3) and np.all(chans["spp"] == 4)
    assert header["kdpar:config_hash"] == s["config_hash"]
    assert header["kdpar:sampler"] == "sobol"
    # non-interactive: no progress bar, one summary line
    assert err.count("\n") == 1 and "12x8, 4 spp, 384 samples" in err


def test_output_of_another_render_needs_force(cfg_path, tmp_path):
    assert run_cli("render", str(cfg_path), "--quiet")[0] == 0
    # the same render again may replace its own outputs
    assert run_cli("render", str(cfg_path), "--quiet")[0] == 0
    outputs = [tmp_path / "out" / n for n in ("image.exr", "image.png", "stats.json")]
    before = [p.read_bytes() for p in outputs]
    code, _, err = run_cli("render", str(cfg_path), "--seed", "9", "--quiet")
    assert code == 2
    assert f"output.dir: {tmp_path / 'out'}: holds the output of another render" in err
    # the refused render left the first render's outputs exactly as they were
    assert [p.read_bytes() for p in outputs] == before
    code, _, err = run_cli("render", str(cfg_path), "--seed", "9", "--force", "--quiet")
    assert code == 0 and err == ""
    assert json.loads((tmp_path / "out" / "stats.json").read_text())["seed"] == 9


def test_output_option_and_set(cfg_path, tmp_path):
    code, _, err = run_cli("render", str(cfg_path), "-o", str(tmp_path / "x"),
                           "--set", "sampler.type=random", "--set", "image.width=5")
    assert code == 0, err
    s = json.loads((tmp_path / "x" / "stats.json").read_text())
    assert s["sampler"] == "random" and s["width"] == 5 and s["samples"] == 5 * 8 * 4


def test_info_json(cfg_path):
    result = CliRunner().invoke(cli, ["info", str(cfg_path), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["dimensions"] == ["x", "y", "t"] and data["D"] == 3
    assert data["N_T"] == 384 and data["memory_estimate_mb"] > 0
    assert data["resolved"]["sampler"] == {"type": "sobol", "batch_size": 65536,
                                           "stream": "render"}


def test_reference_of_closed_form_oracle_is_exact(cfg_path, tmp_path):
    code, _, err = run_cli("reference", str(cfg_path), "--spp", "64", "-o",
                           str(tmp_path / "ref.exr"))
    assert code == 0, err
    rgb, _, header = read_exr(tmp_path / "ref.exr")
    assert header["kdpar:reference"] == "exact"
    from kdpar.config import load_config
    from kdpar.worker import build_oracle

    cfg = load_config(cfg_path)
    np.testing.assert_array_equal(rgb, build_oracle(cfg).exact_image(12, 8).astype(np.float32))


def test_reference_stream_is_independent_of_renders():
    cfg = function_config("defocused_edge", 8, 8, 4, sampler="sobol")
    ref_cfg = reference_config(cfg, 4, "sobol")
    assert ref_cfg.sampler.stream == "reference" and ref_cfg.samples.spp == 4
    a, b = render(cfg).image, render(ref_cfg).image
    assert not np.array_equal(a, b)
    # ... and it is a valid estimate of the same image
    assert np.abs(a - b).mean() < 0.05


class _BadParams(PluginParams):
    type: str = "bad"


class _BadOracle:
    dimensions = ("x", "y")
    provides_aux = False

    def evaluate(self, points, want_aux=False):
        rgb = np.full((len(points), 3), 0.5)
        rgb[::7, 0] = np.nan
        rgb[1::7, 1] = np.inf
        rgb[2::7, 2] = -1.0
        return OracleResult(rgb)

    def referenced_files(self):
        return []

    def close(self):
        pass


@pytest.fixture
def bad_oracle():
    with registry.registered("oracle", registry.Plugin("bad", _BadParams,
                                                       lambda c: _BadOracle())):
        yield


def test_bad_samples_are_sanitised_counted_and_warned(tmp_path, bad_oracle):
    p = tmp_path / "bad.yaml"
    p.write_text(CONFIG.replace("{type: function, name: moving_edge}", "{type: bad}"))
    code, _, err = run_cli("render", str(p))
    assert code == 0, err
    s = json.loads((tmp_path / "out" / "stats.json").read_text())
    n = 12 * 8 * 4
    assert s["sanitized"] == {"nan": len(range(0, n, 7)), "inf": len(range(1, n, 7)),
                              "negative": len(range(2, n, 7))}
    assert "WARNING" in err and "55 NaN" in err
    rgb, _, _ = read_exr(tmp_path / "out" / "image.exr")
    assert np.isfinite(rgb).all() and rgb.min() >= 0
    code, _, err = run_cli("render", str(p), "--set", "samples.strict=true", "-o",
                           str(tmp_path / "strict"))
    assert code == 2 and "samples.strict" in err and "NaN" in err
    assert not (tmp_path / "strict" / "image.exr").exists()


def test_internal_error_exit_1(tmp_path, monkeypatch):
    import kdpar.render as r

    def boom(*a, **k):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(r.RenderJob, "run", boom)
    p = tmp_path / "c.yaml"
    p.write_text(CONFIG)
    code, _, err = run_cli("render", str(p))
    assert code == 1 and "internal error: RuntimeError: kaboom" in err


def test_real_subprocess(cfg_path, tmp_path):
    exe = Path(sys.executable).parent / "kdpar"
    proc = subprocess.run([str(exe), "render", str(cfg_path), "-o", str(tmp_path / "sp")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "sp" / "image.png").is_file()
    proc = subprocess.run([str(exe), "render", str(cfg_path), "--set", "image.width=0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"{cfg_path}: image.width: Input should be greater than "
                                   "or equal to 1 (got 0)")


def test_types_lists_every_registered_type():
    code, out, err = run_cli("types", "--json")
    assert code == 0, err
    listing = json.loads(out)
    assert {k: sorted(v) for k, v in listing.items()} == {
        k: registry.names(k) for k in registry.KINDS}
    assert listing["sampler"]["sobol"].startswith("Owen-scrambled Sobol points")
    code, out, _ = run_cli("types")
    assert code == 0 and "kdpar params TYPE" in out


@pytest.mark.parametrize("kind", registry.KINDS)
def test_params_come_from_the_validating_model(kind):
    for name in registry.names(kind):
        code, out, err = run_cli("params", name, "--json")
        assert code == 0, err
        rows = {r["name"]: r for r in json.loads(out)["params"]}
        fields = registry.get(kind, name).params.model_fields
        assert set(rows) == set(fields) - {"type"}
        for key, row in rows.items():
            f = fields[key]
            if f.default_factory is None and not f.is_required():
                assert row["default"] == ("none" if f.default is None else str(f.default))
            # every parameter says what it means (its Field description or module table);
            # the kdpar sampler's experimental switches have no table rows yet (its owner's
            # module), so it is exempt until they settle
            assert row["meaning"] or name == "kdpar", (name, key)


def test_params_text_and_errors():
    code, out, _ = run_cli("params", "image")
    assert code == 0 and "width" in out and "required" in out and ">= 1, <= 65536" in out
    code, out, _ = run_cli("params", "sampler.kdpar")
    assert code == 0 and "prepare_capacity" in out and "512" in out
    code, _, err = run_cli("params", "sobl")
    assert code == 2 and err.strip().startswith("TYPE: unknown type 'sobl' (did you mean 'sobol'?)")
    assert len(err.strip().splitlines()) == 1


def test_info_shows_the_dropped_parameters_warning(cfg_path):
    cfg_path.write_text(CONFIG.replace("{type: sobol}", "{type: sobol, stream: render}"))
    code, out, err = run_cli("info", str(cfg_path), "--set", "sampler.type=kdpar", "--json")
    assert code == 0, err
    assert "dropped parameters stream" in err
    assert json.loads(out)["resolved"]["sampler"]["type"] == "kdpar"


def test_info_memory_is_close_to_the_measured_peak(root, tmp_path):
    """The figure of `kdpar info` against the peak RSS a render records (both in fresh
    interpreters): the process baseline is measured, so it is within tens of percent."""
    exe = str(Path(sys.executable).parent / "kdpar")
    cfg = str(root / "configs/quickstart.yaml")
    size = ["--set", "image.width=128", "--set", "image.height=96",
            "--set", "executor.type=serial"]       # the config's pool: the main process only
    proc = subprocess.run([exe, "info", cfg, *size, "--json"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    proc = subprocess.run([exe, "render", cfg, *size, "-o", str(tmp_path), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    peak = json.loads((tmp_path / "stats.json").read_text())["peak_rss_mb"]
    assert info["memory"]["workers"] == 0 and info["memory"]["main_process_mb"] > 100
    assert 0.75 * peak <= info["memory_estimate_mb"] <= 1.35 * peak, (info["memory"], peak)


@pytest.mark.parametrize("dims, why", [(("y", "x"), "must start with x, y"),
                                       (("x", "y", "lens_u"), "lens_u and lens_v come together"),
                                       (("x", "y", "light_u", "t"), "in the order"),
                                       (("x", "y", "depth"), "unknown dimension")])
def test_an_oracles_dimensions_are_validated(tmp_path, dims, why):
    class Odd(_BadOracle):
        dimensions = dims

    with registry.registered("oracle", registry.Plugin("bad", _BadParams, lambda c: Odd())):
        p = tmp_path / "odd.yaml"
        p.write_text(CONFIG.replace("{type: function, name: moving_edge}", "{type: bad}"))
        for cmd in ("render", "info"):
            code, _, err = run_cli(cmd, str(p), "-o" if cmd == "render" else "--json",
                                   *([str(tmp_path / "o")] if cmd == "render" else []))
            assert code == 2 and len(err.strip().splitlines()) == 1, err
            assert f"{p}: oracle.type: oracle 'bad' declares unusable dimensions" in err
            assert why in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("sets", [
    ["image.width=65536", "image.height=65536", "samples.spp=1048576"],
    ["image.width=2048", "image.height=2048", "samples.spp=65536", "sampler.type=kdpar"],
    ["image.width=65536", "image.height=65536", "samples.spp=1", "sampler.type=random"],
])
def test_impossible_sizes_are_refused_up_front_with_the_estimate(cfg_path, tmp_path, sets):
    args = [a for s in sets for a in ("--set", s)]
    code, _, err = run_cli("render", str(cfg_path), *args, "-o", str(tmp_path / "big"))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"{cfg_path}: image: the render needs about " in err and "GiB" in err
    assert "more than this machine's" in err
    assert not (tmp_path / "big").exists()
    code, out, err = run_cli("info", str(cfg_path), *args, "--json")
    assert code == 0 and json.loads(out)["fits_in_memory"] is False and "refuses it" in err


def test_reference_spp_is_bounded_like_samples_spp(cfg_path, tmp_path):
    code, _, err = run_cli("reference", str(cfg_path), "--spp", str((1 << 20) + 1), "-o",
                           str(tmp_path / "r.exr"))
    assert code == 2 and "'--spp': 1048577 is not in the range 1<=x<=1048576" in err
    assert len(err.strip().splitlines()) == 1
    code, _, err = run_cli("reference", str(cfg_path), "--spp", "4", "-o",
                           str(tmp_path / "r.png"))
    assert code == 2 and "a reference is a linear float EXR: name it .exr" in err
    assert not (tmp_path / "r.png").exists()


def test_the_pool_is_started_early_only_for_a_config_that_uses_it(tmp_path, monkeypatch):
    from kdpar import cli
    from kdpar.executors import fork_server

    started = []
    monkeypatch.setattr(fork_server, "start", lambda: started.append(1))
    cases = [("seed: 1\n", (), 1), ("executor: {type: serial}\n", (), 0),
             ("seed: 1\n", ("executor.type=serial",), 0),
             ("executor: {type: serial}\n", ("executor.type=process",), 1),
             ("seed: 1\n", ("executor={type: dask}",), 0), ("executor: [\n", (), 0)]
    for i, (text, sets, want) in enumerate(cases):
        path = tmp_path / f"c{i}.yaml"
        path.write_text(text)
        started.clear()
        cli._start_pool_early(str(path), sets)
        assert len(started) == want, (text, sets)
    cli._start_pool_early(str(tmp_path / "missing.yaml"), ())   # the real load reports it
    assert len(started) == 0
