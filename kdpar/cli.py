"""The ``kdpar`` command line (click).

Exit codes: 0 success; 2 for every user error (one line ``FILE: FIELD: what is wrong`` on
stderr, no traceback unless ``--debug``); 130 on Ctrl-C; 1 only for an internal bug.
"""

from __future__ import annotations

import gc
import json
import logging
import os
import shlex
import sys
import traceback
from pathlib import Path

import click
import numpy as np
import yaml

from kdpar import __version__
from kdpar.errors import UserError
from kdpar.limits import MAX_SPP
from kdpar.log import logger

_state = {"debug": False}


def _setup_logging(quiet: bool) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("kdpar: %(levelname)s: %(message)s"))
    for h in list(logger.handlers):
        if isinstance(h, logging.StreamHandler) and h.stream in (sys.stderr, sys.__stderr__):
            logger.removeHandler(h)
    logger.addHandler(handler)
    logger.setLevel(logging.ERROR if quiet else logging.WARNING)


def _path_option(value: str, option: str) -> Path:
    """The absolute path of a command-line path option; an empty one is an error."""
    if not value.strip():
        raise UserError("empty path", None, option)
    try:
        return Path(value).expanduser().resolve()
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop
        raise UserError(f"cannot resolve {value}: {exc}", None, option) from None


def _start_pool_early(config_path: str, sets: tuple[str, ...]) -> None:
    """Start the process pool's fork server now when the config will use the pool (its
    ``executor.type``, read from the raw YAML and the ``--set`` overrides; ``process`` is
    the default), so that its imports overlap loading and checking the config (about 0.5
    s). A guess only: a config that fails to load later just leaves an idle server.

    The server is told no sampler to warm (:func:`kdpar.warm.warm_builtin`): in a single
    render the server is on the critical path, and its kernels' load there (0.4 s for
    kdpar) delayed the first worker by as much as it saved it, while each worker loading
    its own runs in parallel (docs/sampler_overhead.md, round 12). A sweep, or a process
    that renders again, has it warm them."""
    import yaml

    try:
        with open(config_path, encoding="utf-8") as f:
            raw = yaml.safe_load(f)
        kind = ((raw or {}).get("executor") or {}).get("type", "process")
        for item in sets:
            key, _, value = item.partition("=")
            if key.strip() == "executor.type":
                kind = yaml.safe_load(value)
            elif key.strip() == "executor":
                kind = (yaml.safe_load(value) or {}).get("type", "process")
    except Exception:   # the real load reports the problem
        return
    if kind == "process":
        from kdpar.executors import fork_server

        fork_server.start()


def _load(config_path: str, sets: tuple[str, ...], seed: int | None = None):
    from kdpar.config import load_config, parse_overrides

    return load_config(config_path, parse_overrides(sets), seed=seed)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="kdpar")
@click.option("--debug", is_flag=True, help="Show Python tracebacks for every error.")
def cli(debug: bool) -> None:
    """kdpar: KD-tree based parallel adaptive rendering."""
    _state["debug"] = debug or bool(os.environ.get("KDPAR_DEBUG"))


SET_HELP = "Override a config value: dotted KEY=VALUE (VALUE is YAML). Repeatable."


@cli.command()
@click.argument("config")
@click.option("-o", "--output", "out", help="Output folder (default: the config's output.dir).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
@click.option("--seed", type=int, help="Override the config's seed.")
@click.option("--force", is_flag=True, help="Overwrite the outputs of another render.")
@click.option("--quiet", is_flag=True, help="No progress bar, summary or warnings.")
@click.option("--reference", help="Reference image: error metrics go into stats.json.")
@click.option("--resume", is_flag=True,
              help="Reuse the finished tasks in OUTPUT/checkpoint (same config hash only).")
@click.option("--save-samples", is_flag=True,
              help="Also write OUTPUT/samples.npz, the sample set (output.save_samples).")
def render(config: str, out: str | None, sets: tuple[str, ...], seed: int | None, force: bool,
           quiet: bool, reference: str | None, resume: bool, save_samples: bool) -> None:
    """Render CONFIG: writes image.exr, image.png and stats.json (and samples.npz with
    --save-samples: kdpar visualize draws it).

    Finished tasks are checkpointed in OUTPUT/checkpoint while the render runs (removed
    when it succeeds); after a crash or Ctrl-C, --resume re-runs only the unfinished ones.
    """
    _start_pool_early(config, sets)     # before the imports below (0.2 s): they overlap it
    from kdpar.checkpoint import Checkpoint
    from kdpar.outdir import OutputFolder
    from kdpar.progress import ProgressBar
    from kdpar.render import RenderJob, load_reference, write_outputs

    _setup_logging(quiet)
    from kdpar.warm import init_numba_in_background

    init_numba_in_background()          # overlaps loading the config
    if save_samples:
        sets = (*sets, "output.save_samples=true")
    cfg = _load(config, sets, seed)
    if out is not None:
        folder = OutputFolder(_path_option(out, "-o"), None, "-o")
    else:
        folder = OutputFolder(cfg.output.dir, cfg.source, "output.dir")
    ref = load_reference(_path_option(reference, "--reference"), cfg) if reference else None
    again = ["kdpar", "render", config, "-o", str(folder.path),
             *[a for s in sets for a in ("--set", s)],
             *(["--seed", str(seed)] if seed is not None else []),
             *(["--force"] if force else []),
             *(["--reference", str(Path(reference).resolve())] if reference else []),
             "--resume"]
    with RenderJob(cfg) as job, folder:
        folder.claim(job.config_hash, force)
        # what the imports, the config and the oracle made (numba's and pydantic's objects
        # among them) lives as long as the render: the collector's full passes skip it
        # while the render runs (they took 0.05-0.13 s of its main process); unfrozen after,
        # so a caller that goes on (the test suite) collects it as before
        gc.freeze()
        bar = ProgressBar(enabled=None if not quiet else False)
        try:
            try:
                result = job.run(progress=bar.update, reference=ref, reference_name=str(
                    Path(reference).resolve()) if reference else None,
                    checkpoint=folder.checkpoint, resume=resume)
            finally:
                bar.close()
            write_outputs(result, folder.path, cfg.output.exposure)
        except KeyboardInterrupt:
            saved = len(list(folder.checkpoint.glob("task_*.json")))
            click.echo(f"kdpar: interrupted; {saved} finished task(s) kept in "
                       f"{folder.checkpoint}; resume with: {shlex.join(again)}", err=True)
            sys.exit(130)
        finally:
            gc.unfreeze()
        Checkpoint(folder.checkpoint, job.config_hash).clear()
    s = result.stats
    bad = sum(s["sanitized"].values())
    if bad:
        logger.warning("the oracle returned %d NaN, %d Inf and %d negative samples; they were "
                       "set to 0 (counted in stats.json 'sanitized'; samples.strict makes this "
                       "an error)", s["sanitized"]["nan"], s["sanitized"]["inf"],
                       s["sanitized"]["negative"])
    if s["nonfinite_aovs"]:
        logger.warning("non-finite values in the film were written as 0 (Z: inf): %s "
                       "(stats.json 'nonfinite_aovs')",
                       ", ".join(f"{k} {v}" for k, v in s["nonfinite_aovs"].items()))
    if not quiet:
        click.echo(f"kdpar: {s['width']}x{s['height']}, {s['spp']} spp, {s['samples']} samples "
                   f"({s['sampler']}, {'/'.join(s['dimensions'])}; {s['executor']} executor, "
                   f"{s['tasks']} task{'s' * (s['tasks'] != 1)} on {s['worker_processes']} "
                   f"worker{'s' * (s['worker_processes'] != 1)}) in {s['wall_s']:.2f} s "
                   f"-> {folder.path}", err=True)


@cli.command()
@click.argument("config")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def info(config: str, sets: tuple[str, ...], as_json: bool) -> None:
    """Show the dimensions, N_T, the resolved config and a memory figure (measured process
    baselines plus the estimated image and sampler data)."""
    from kdpar.config import config_hash
    from kdpar.estimate import estimate_memory, fits
    from kdpar.preferred_batch import with_preferred_batch
    from kdpar.worker import build_oracle, build_sampler

    _setup_logging(quiet=False)  # warnings (e.g. dropped parameters) go to stderr
    cfg = _load(config, sets)
    oracle = build_oracle(cfg)
    try:
        cfg = with_preferred_batch(cfg, oracle)  # as kdpar render would
        dims = list(oracle.dimensions)
        chash = config_hash(cfg, oracle.referenced_files())
        tasks = build_sampler(cfg).predict_tasks(cfg, tuple(dims))
        memory = estimate_memory(cfg, oracle, tasks)
        too_big = fits(cfg, len(dims))
        notes = [str(n) for n in getattr(oracle, "notes", ())]  # optional oracle extension
    finally:
        oracle.close()
    data = {
        "config": str(cfg.source),
        "dimensions": dims,
        "D": len(dims),
        "oracle_notes": notes,
        "N_T": cfg.total_samples,
        "tasks_predicted": tasks,
        "config_hash": chash,
        "memory_estimate_mb": memory.total_mb,
        "memory": memory.to_json(),
        "fits_in_memory": too_big is None,
        "resolved": cfg.model_dump(mode="json"),
    }
    if too_big is not None:
        logger.warning("%s: %s (kdpar render refuses it)", cfg.source, too_big)
    if as_json:
        click.echo(json.dumps(data, indent=2))
        return
    m = memory
    click.echo(f"config:      {data['config']}")
    click.echo(f"dimensions:  {', '.join(dims)} (D = {len(dims)})")
    for note in notes:
        click.echo(f"oracle:      {note}")
    click.echo(f"N_T:         {data['N_T']} samples")
    click.echo(f"memory:      ~{m.total_mb:.0f} MiB peak RSS: {m.main_process_mb:.0f} MiB main "
               f"process + {m.workers} worker(s) x {m.worker_process_mb:.0f} MiB (measured "
               f"here) + {m.data_mb:.1f} MiB film and sampler data (estimated); not counted: "
               "jitted sampler kernels, a Dask scheduler, remote workers")
    click.echo(f"config hash: {data['config_hash']}")
    click.echo("resolved config:")
    click.echo(yaml.safe_dump(data["resolved"], sort_keys=False).rstrip())


@cli.command()
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def types(as_json: bool) -> None:
    """List the oracle, sampler and executor types a config's `type` may name."""
    from kdpar.describe import types_listing, types_text

    click.echo(json.dumps(types_listing(), indent=2) if as_json else types_text())


@cli.command()
@click.argument("type_name", metavar="TYPE")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def params(type_name: str, as_json: bool) -> None:
    """List the parameters of TYPE (a type of `kdpar types`, KIND.TYPE, or one of the config
    blocks image, samples, output, regression): type, default, constraints, meaning."""
    from kdpar.describe import params_of, params_text

    if as_json:
        title, rows = params_of(type_name)
        click.echo(json.dumps({"type": title, "params": [r.to_json() for r in rows]},
                              indent=2))
    else:
        click.echo(params_text(type_name))


@cli.command()
@click.argument("config")
@click.option("--spp", type=click.IntRange(min=1, max=MAX_SPP), required=True,
              help="Reference spp (at most 2^20, like samples.spp).")
@click.option("-o", "--output", "out", required=True, help="The reference EXR to write.")
@click.option("--sampler", type=click.Choice(["random", "sobol"]), default="sobol",
              show_default=True)
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
@click.option("--quiet", is_flag=True)
def reference(config: str, spp: int, out: str, sampler: str, sets: tuple[str, ...],
              quiet: bool) -> None:
    """Render a high-spp reference of CONFIG (exact for closed-form oracles) into a linear
    EXR (the -o name must end in .exr)."""
    from kdpar.reference import make_reference

    _setup_logging(quiet)
    target = _path_option(out, "-o")
    if target.suffix.lower() != ".exr":
        raise UserError(f"a reference is a linear float EXR: name it .exr (got "
                        f"'{target.name}')", None, "-o")
    cfg = _load(config, sets)
    how = make_reference(cfg, spp, sampler, target)
    if not quiet:
        click.echo(f"kdpar: reference ({how}) -> {target}", err=True)


@cli.command()
@click.argument("image")
@click.argument("ref", metavar="REFERENCE")
@click.option("--json", "as_json", is_flag=True, help="Print exactly the JSON object.")
def compare(image: str, ref: str, as_json: bool) -> None:
    """Compare IMAGE with REFERENCE: MSE, relMSE, PSNR, FLIP.

    Both must be RGB images of one size with finite values (else exit 2 saying why). PSNR
    is inf for identical images (--json: the string "inf", which float() reads)."""
    from kdpar.io.images import read_image
    from kdpar.metrics import all_metrics

    a, b = read_image(image), read_image(ref)
    if a.shape != b.shape:
        raise UserError(f"is {a.shape[1]}x{a.shape[0]}, the reference {ref} is "
                        f"{b.shape[1]}x{b.shape[0]}", image)
    for path, img in ((image, a), (ref, b)):
        bad = int(np.count_nonzero(~np.isfinite(img)))
        if bad:
            raise UserError(f"{bad} pixel value(s) are NaN or infinite: the metrics are "
                            "undefined", path)
    m = all_metrics(a, b)
    if as_json:
        click.echo(json.dumps({k: (v if np.isfinite(v) else "inf") for k, v in m.items()}))
    else:
        for k, v in m.items():
            click.echo(f"{k:7s} {v:.6g}" + ("  (identical images)" if np.isinf(v) else ""))


@cli.command()
@click.argument("configs", nargs=-1, required=True)
@click.option("--update", is_flag=True,
              help="(Re)create the references first (deliberately: they are kept in the repo).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("-o", "--output", "out",
              help="Folder for the rendered images (default: <tmp>/kdpar-check).")
def check(configs: tuple[str, ...], update: bool, as_json: bool, out: str | None) -> None:
    """Regression-check each CONFIG against the reference of its `regression` block.

    A folder stands for every config with a regression block below it; a quoted glob
    ('configs/**/*.yaml') is expanded recursively.

    Prints one line per config (metric, value, bound, pass/fail, time). Exit status: 0 when
    all pass, 3 when any fails, 2 for a user error (FILE: FIELD: message).
    """
    from kdpar.check import check_configs, exit_status

    _setup_logging(quiet=as_json)
    results = check_configs(configs, update=update, root=Path(out).resolve() if out else None)
    if as_json:
        click.echo(json.dumps({"passed": all(r.passed for r in results),
                               "checks": [r.to_json() for r in results]}, indent=2))
    else:
        for r in results:
            if r.updated:
                click.echo(f"UPDATED {r.reference} ({r.updated})")
            click.echo(r.line())
            if not r.passed and r.rendered is not None:
                click.echo(f"      rendered: {r.rendered}  reference: {r.reference}")
    status = exit_status(results)
    if status:
        sys.exit(status)


@cli.command()
@click.argument("source", metavar="RUN_DIR|SAMPLES.npz")
@click.option("--dims", help="Two or three dimensions as the axes, e.g. x,y,t (default: the "
              "first three; a 2-D problem is drawn flat).")
@click.option("--slice", "slices", multiple=True, metavar="NAME=LO:HI",
              help="Keep LO <= NAME < HI (in [0, 1]); repeatable. Other dimensions are "
              "projected over their full range.")
@click.option("--color", type=click.Choice(["rgb", "luminance", "error", "subspace", "depth"]),
              help="What colours the points (default: rgb).")
@click.option("--boxes", type=click.Choice(["none", "subspaces", "leaves"]),
              help="Wireframes of the subspaces or the final leaves that meet the slices "
              "(default: none).")
@click.option("--max-points", type=click.IntRange(min=1), default=1_000_000,
              show_default=True, help="Subsample larger clouds (the picture says so).")
@click.option("--hide-fakes", is_flag=True, help="Leave out fake samples and band leaves.")
@click.option("--hide-outliers", is_flag=True, help="Leave out removed outliers.")
@click.option("--density", is_flag=True,
              help="Draw the per-pixel sample density beside the render instead.")
@click.option("-o", "--output", "out",
              help="The PNG to write (default: samples.png or spp.png beside the samples).")
@click.option("--size", metavar="WxH", help="Picture size in pixels (default: 1200x1000).")
@click.option("--interactive", is_flag=True, help="Open a window (needs a display).")
def visualize(source: str, dims: str | None, slices: tuple[str, ...], color: str | None,
              boxes: str | None, max_points: int, hide_fakes: bool, hide_outliers: bool,
              density: bool, out: str | None, size: str | None, interactive: bool) -> None:
    """Draw the sample cloud of a render made with --save-samples (RUN_DIR/samples.npz):
    three dimensions as axes, slices of the others, kd-tree boxes as wireframes;
    off-screen PNG by default."""
    from kdpar.visualize import run

    _setup_logging(quiet=False)
    target, summary = run(source, dims=dims, slices=slices, color=color, boxes=boxes,
                          max_points=max_points, hide_fakes=hide_fakes,
                          hide_outliers=hide_outliers, density=density,
                          out=_path_option(out, "-o") if out is not None else None,
                          interactive=interactive, size=size)
    click.echo(f"kdpar: {summary}" + (f" -> {target}" if target else ""), err=True)


@cli.command()
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("--vary", "vary", multiple=True, required=True, metavar="KEY=V1,V2,...",
              help="A dotted config key and its values (one value just sets it). Repeatable: "
                   "the grid is their product.")
@click.option("--seeds", type=click.IntRange(min=1), default=1, show_default=True,
              help="Render seeds config.seed .. config.seed + N - 1 of every grid point.")
@click.option("--reference", type=click.Path(dir_okay=False),
              help="Reference image for every run (default: exact, or rendered and cached).")
@click.option("--reference-spp", type=click.IntRange(min=1), default=1024, show_default=True,
              help="spp of a rendered reference (Sobol, reference stream).")
@click.option("--metric", type=click.Choice(["relmse", "mse", "psnr", "flip"]),
              default="relmse", show_default=True, help="Error metric of plots and summary.")
@click.option("--cache", type=click.Path(file_okay=False),
              help="Folder of cached references (default: ~/.cache/kdpar/references).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help=SET_HELP)
@click.option("-o", "--output", "out", type=click.Path(file_okay=False), required=True,
              help="Output folder: runs/, results.csv, plots, summary.md.")
@click.option("--quiet", is_flag=True, help="No progress lines.")
def sweep(config: str, vary: tuple[str, ...], seeds: int, reference: str | None,
          reference_spp: int, metric: str, cache: str | None, sets: tuple[str, ...],
          out: str, quiet: bool) -> None:
    """Render CONFIG over a grid of values and seeds; measure error, time and memory.

    Writes OUTPUT/results.csv (a row per run), error_vs_spp.png, error_vs_time.png,
    crops.png and summary.md. Finished runs are reused when the sweep is run again.
    """
    from kdpar.config import parse_overrides
    from kdpar.sweep import progress_line, run_sweep

    _setup_logging(quiet)

    def show(done, total, run, res):
        if not quiet:
            click.echo(f"kdpar sweep: {progress_line(done, total, run, res, metric)}", err=True)

    def rendering_reference(path):
        if not quiet:
            click.echo(f"kdpar sweep: rendering reference ({reference_spp} spp) -> {path}",
                       err=True)

    result = run_sweep(config, vary, Path(out).resolve(), seeds=seeds,
                       reference=Path(reference) if reference else None,
                       reference_spp=reference_spp, cache=Path(cache) if cache else None,
                       sets=parse_overrides(sets), metric=metric,
                       command=shlex.join(["kdpar", "sweep", config,
                                           *[a for v in vary for a in ("--vary", v)],
                                           *[a for v in sets for a in ("--set", v)],
                                           "--seeds", str(seeds), "-o", out]),
                       progress=show, on_reference=rendering_reference)
    if not quiet:
        click.echo(f"kdpar sweep: {len(result.results)} runs, {len(result.failures)} failed, "
                   f"{result.seconds:.1f} s -> {result.out}", err=True)
    if result.failures:
        sys.exit(2)


def main(argv: list[str] | None = None) -> None:
    """Entry point: runs the click group and maps errors to exit codes."""
    try:
        # with standalone_mode=False click returns the code of ctx.exit(code) instead of
        # raising it
        status = cli.main(args=argv, prog_name="kdpar", standalone_mode=False)
        if isinstance(status, int) and status != 0:
            sys.exit(status)
    except click.exceptions.Abort:
        click.echo("kdpar: interrupted", err=True)
        sys.exit(130)
    except KeyboardInterrupt:
        click.echo("kdpar: interrupted", err=True)
        sys.exit(130)
    except click.UsageError as exc:  # one line, like every other user error
        where = exc.ctx.command_path if exc.ctx is not None else "kdpar"
        click.echo(f"{where}: {exc.format_message()} (see {where} --help)", err=True)
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except UserError as exc:
        if _state["debug"]:
            traceback.print_exc()
        click.echo(str(exc), err=True)
        sys.exit(2)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except Exception:
        if _state["debug"]:
            traceback.print_exc()
        else:
            exc = sys.exc_info()[1]
            click.echo(f"kdpar: internal error: {type(exc).__name__}: {exc} "
                       "(rerun with --debug for the traceback)", err=True)
        sys.exit(1)
    sys.exit(0)
