"""The sample set (``--save-samples``, ``samples.npz``): what every sampler records, that
recording changes no pixel, that it survives executors, checkpoints and the output folder's
rules, and that the format is versioned and loads with plain numpy."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from kdpar import registry, sampleset
from kdpar.checkpoint import Checkpoint
from kdpar.config.load import validate_config
from kdpar.errors import UserError
from kdpar.render import render, write_outputs
from tests.cli_util import run_cli

DATA = Path(__file__).parent / "data"
# M_c (eq. 1) small enough that these tiny renders get 8-11 subspaces
PAPER = {"type": "kdpar", "preset": "paper", "M_c": 1024}  # darts, fakes, final split
STAGED = {"type": "kdpar", "M_c": 1024}          # the default: base pass, stratified darts


def config(out: Path, sampler: dict | str = PAPER, name: str = "defocused_edge",
           w: int = 24, h: int = 16, spp: int = 4, save: bool = True, **extra):
    return validate_config({
        "oracle": {"type": "function", "name": name},
        "image": {"width": w, "height": h}, "samples": {"spp": spp},
        "sampler": {"type": sampler} if isinstance(sampler, str) else dict(sampler),
        "executor": extra.pop("executor", {"type": "serial"}),
        "output": {"dir": str(out), "save_samples": save}, "seed": 5, **extra})


def saved(tmp_path: Path, *args, **kw) -> tuple[sampleset.SampleSet, object]:
    cfg = config(tmp_path, *args, **kw)
    res = render(cfg)
    write_outputs(res, tmp_path)
    return sampleset.load(tmp_path / "samples.npz"), res


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """The kdpar paper path (darts, fake samples, final split, outlier removal) in 4-D."""
    return saved(tmp_path_factory.mktemp("paper"))


def test_recording_changes_no_pixel_and_writes_the_file_beside_the_image(paper, tmp_path):
    ss, res = paper
    plain = render(config(tmp_path, save=False))
    assert plain.samples is None
    assert np.array_equal(plain.image, res.image)
    for k, v in plain.aovs.items():
        assert np.array_equal(v, res.aovs[k]), k
    on, off = (render(config(tmp_path, STAGED, save=s)) for s in (True, False))  # default
    assert on.samples is not None and np.array_equal(on.image, off.image)
    assert all(np.array_equal(v, on.aovs[k]) for k, v in off.aovs.items())
    folder = ss.path.parent
    assert sorted(p.name for p in folder.iterdir()) == ["image.exr", "image.png",
                                                        "samples.npz", "stats.json"]
    stats = json.loads((folder / "stats.json").read_text())
    assert ss.meta["config_hash"] == stats["config_hash"]
    assert ss.dimensions == tuple(stats["dimensions"]) == ("x", "y", "lens_u", "lens_v")


def test_kdpar_paper_path_records_its_trees(paper):
    ss, res = paper
    st = res.stats["sampler_stats"]
    n_t = res.stats["N_T"]
    real = ~ss.fake
    assert real.sum() == n_t                                   # every real sample, once
    assert ss.fake.sum() >= st["fake_samples"] > 0             # + neighbours' in the band
    assert np.isnan(ss.rgb[ss.fake]).all() and np.isfinite(ss.rgb[real]).all()
    # every sample lies in its leaf, every leaf in its subtree; inner leaves = the stats'
    lo, hi = ss.leaves.lo[ss.leaf], ss.leaves.hi[ss.leaf]
    assert (ss.leaf >= 0).all() and ((ss.points >= lo) & (ss.points < hi)).all()
    assert (ss.leaves.subspace[ss.leaf] == ss.subspace).all()
    used = np.zeros(len(ss.leaves), bool)
    used[ss.leaf[real]] = True
    assert np.count_nonzero(used & ~ss.leaves.band) == st["leaves"] == n_t
    # the subspace boxes are the global tree's leaves: they tile the unit cube, and hold
    # their real samples; fake samples lie outside their own subspace
    assert len(ss.subspaces) == st["N_Delta"] == res.stats["tasks"]
    assert np.prod(ss.subspaces.hi - ss.subspaces.lo, axis=1).sum() == pytest.approx(1.0)
    box_lo, box_hi = ss.subspaces.lo[ss.subspace], ss.subspaces.hi[ss.subspace]
    inside = np.all((ss.points >= box_lo) & (ss.points < box_hi), axis=1)
    assert inside[real].all() and not inside[ss.fake].any()
    # error: per unit volume of the sample's leaf, finite for real samples, none in bands
    assert np.isfinite(ss.error[real]).all() and (ss.error[real] >= 0).all()
    assert np.isnan(ss.leaves.error[ss.leaves.band]).all()
    assert np.array_equal(ss.error[real], ss.leaves.error[ss.leaf[real]])
    assert ss.luminance[real] == pytest.approx(ss.rgb[real] @ sampleset.REC709, rel=1e-6)
    # the samples per pixel are the film's spp AOV
    assert np.array_equal(sampleset.samples_per_pixel(ss), res.aovs["spp"])


@pytest.mark.parametrize("sampler", [PAPER, STAGED], ids=["paper", "default"])
def test_removed_outliers_are_flagged(tmp_path, monkeypatch, sampler):
    from oracles.functions import FunctionOracle

    orig = FunctionOracle.evaluate

    def fiery(self, points, want_aux=False):       # isolated fireflies, ~0.3 % of samples
        res = orig(self, points, want_aux)
        hot = np.modf(points[:, 0] * 9973.1 + points[:, 1] * 7919.7)[0] < 0.003
        res.rgb[hot] *= 1e4
        return res

    monkeypatch.setattr(FunctionOracle, "evaluate", fiery)
    ss, res = saved(tmp_path, {**sampler, "noise_removal": True}, name="edge", w=32, h=32,
                    spp=4)
    removed = res.stats["sampler_stats"]["outliers_removed"]
    assert removed > 0
    assert ss.outlier.sum() == removed and not (ss.outlier & ss.fake).any()
    hot = ss.outlier & (ss.luminance > 100)
    assert hot.sum() == removed                    # the fireflies, nothing else


@pytest.mark.parametrize("sampler", [STAGED, {**STAGED, "budgets": "prepare"}],
                         ids=["base-pass-prelude", "prepare-budgets"])
def test_kdpar_staged_path_records_its_trees(tmp_path, sampler):
    ss, res = saved(tmp_path, sampler)
    st = res.stats["sampler_stats"]
    assert len(ss) == res.stats["N_T"] and not ss.fake.any() and not ss.outlier.any()
    assert len(ss.leaves) == st["leaves"] and not ss.leaves.band.any()
    assert len(ss.subspaces) == st["N_Delta"]
    lo, hi = ss.leaves.lo[ss.leaf], ss.leaves.hi[ss.leaf]
    assert ((ss.points >= lo) & (ss.points < hi)).all()
    # the sub-trees tile their subspaces
    vol = np.prod(ss.leaves.hi - ss.leaves.lo, axis=1)
    sub = np.prod(ss.subspaces.hi - ss.subspaces.lo, axis=1)
    assert np.bincount(ss.leaves.subspace, weights=vol) == pytest.approx(sub)
    assert np.isfinite(ss.error).all()
    assert np.array_equal(sampleset.samples_per_pixel(ss), res.aovs["spp"])


TREELESS = ["random", "stratified", "sobol", "pixel_adaptive", "mitchell"]


def test_every_sampler_records_its_samples(tmp_path):
    """A sampler added to the registry must fill TaskResult.sample_record (else samples.npz
    cannot be written): every registered type, a tiny render each."""
    for name in registry.names("sampler"):
        res = render(config(tmp_path / name, name, name="moving_edge", w=8, h=8, spp=4))
        real = ~res.samples["fake"]
        assert real.sum() == res.stats["N_T"], name
        assert np.array_equal(res.samples["points"].shape, (len(real), 3)), name


@pytest.mark.parametrize("sampler", TREELESS)
def test_baselines_record_their_samples_and_no_boxes(tmp_path, sampler):
    ss, res = saved(tmp_path, sampler, name="moving_edge", spp=8)
    assert len(ss) == res.stats["N_T"] and not ss.fake.any() and not ss.outlier.any()
    assert ss.leaves is None and ss.subspaces is None and ss.error is None
    assert ss.dimensions == ("x", "y", "t") and ss.points.shape == (len(ss), 3)
    assert ((ss.points >= 0) & (ss.points < 1)).all()
    assert np.array_equal(sampleset.samples_per_pixel(ss), res.aovs["spp"])
    assert np.array_equal(np.unique(ss.subspace), np.arange(res.stats["tasks"]))
    # the recorded values are the values the film summed: a pixel's mean is its colour
    w, h = 24, 16
    flat = np.minimum((ss.points[:, 1] * h).astype(int), h - 1) * w + \
        np.minimum((ss.points[:, 0] * w).astype(int), w - 1)
    sums = np.stack([np.bincount(flat, ss.rgb[:, c].astype(np.float64), w * h)
                     for c in range(3)], -1).reshape(h, w, 3)
    n = res.aovs["spp"][..., None]
    assert np.divide(sums, n, where=n > 0, out=np.zeros_like(sums)) == pytest.approx(
        res.image, abs=1e-6)


def test_depth_is_recorded_when_the_oracle_gives_it(tmp_path, root):
    cfg = validate_config({
        "scene": str(root / "scenes/quickstart.yaml"), "oracle": {"type": "analytic"},
        "image": {"width": 12, "height": 10}, "samples": {"spp": 2},
        "sampler": {"type": "sobol"}, "executor": {"type": "serial"},
        "output": {"dir": str(tmp_path), "save_samples": True}})
    write_outputs(render(cfg), tmp_path)
    ss = sampleset.load(tmp_path / "samples.npz")
    assert ss.depth is not None and len(ss.depth) == 240
    assert (np.isfinite(ss.depth) | np.isposinf(ss.depth)).all()
    assert (ss.depth[np.isfinite(ss.depth)] > 0).all()


def test_executors_give_the_same_sample_set(paper, tmp_path):
    ss, _ = paper
    other, _ = saved(tmp_path, executor={"type": "process", "workers": 2})
    for key in ("points", "rgb", "error", "subspace", "leaf", "fake", "outlier"):
        assert np.array_equal(getattr(ss, key), getattr(other, key), equal_nan=True), key
    assert np.array_equal(ss.leaves.lo, other.leaves.lo)


def test_checkpointed_records_resume_and_tasks_without_one_run_again(paper, tmp_path):
    ss, _ = paper
    ck = tmp_path / "ck"
    render(config(tmp_path, save=False), checkpoint=ck)         # a checkpoint, no records
    res = render(config(tmp_path), checkpoint=ck, resume=True)
    assert res.stats["resumed_tasks"] == 0                      # every task ran again
    assert np.array_equal(res.samples["points"], ss.points)
    again = render(config(tmp_path), checkpoint=ck, resume=True)
    assert again.stats["resumed_tasks"] == again.stats["tasks"]  # records from the files
    for key, value in res.samples.items():
        assert np.array_equal(value, again.samples[key], equal_nan=value.dtype.kind == "f")
    r = next(iter(Checkpoint(ck, res.stats["config_hash"]).load_results({0}).values()))
    assert set(r.sample_record) >= {"points", "rgb", "leaf_lo", "fake"}


@pytest.mark.parametrize("sampler", ["pixel_adaptive", "mitchell"])
def test_a_plan_checkpointed_without_its_first_pass_is_refused(tmp_path, sampler):
    ck = tmp_path / "ck"
    render(config(tmp_path, sampler, save=False), checkpoint=ck)
    with pytest.raises(UserError, match="without the sample set"):
        render(config(tmp_path, sampler), checkpoint=ck, resume=True)


@pytest.mark.parametrize("sampler", ["mdas", "mdas_iso"])
def test_mdas_records_its_global_tree(tmp_path, sampler):
    ss, res = saved(tmp_path, sampler, name="moving_edge", spp=8)
    assert len(ss) == res.stats["N_T"] and not ss.fake.any() and ss.subspaces is None
    assert len(ss.leaves) == res.stats["sampler_stats"]["leaves"]
    held = ss.leaf >= 0
    assert len(ss) - held.sum() == res.stats["sampler_stats"]["dropped"]
    lo, hi = ss.leaves.lo[ss.leaf[held]], ss.leaves.hi[ss.leaf[held]]
    assert ((ss.points[held] >= lo) & (ss.points[held] < hi)).all()
    assert np.prod(ss.leaves.hi - ss.leaves.lo, axis=1).sum() == pytest.approx(1.0)
    assert np.isfinite(ss.error[held]).all()
    assert np.array_equal(sampleset.samples_per_pixel(ss), res.aovs["spp"])


def test_cli_flag_and_the_output_folder(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("oracle: {type: function, name: disc}\nimage: {width: 8, height: 6}\n"
                   "samples: {spp: 2}\nsampler: {type: sobol}\nexecutor: {type: serial}\n"
                   "output: {dir: out}\n")
    out = tmp_path / "out"
    assert run_cli("render", str(cfg), "--quiet", "--save-samples")[0] == 0
    assert len(sampleset.load(out / "samples.npz")) == 96
    # a render without samples removes the earlier render's
    assert run_cli("render", str(cfg), "--quiet")[0] == 0
    assert not (out / "samples.npz").exists()
    # someone else's samples.npz with no stats.json is kept unless --force
    shutil.rmtree(out)
    out.mkdir()
    (out / "samples.npz").write_bytes(b"theirs")
    code, _, err = run_cli("render", str(cfg), "--quiet", "--save-samples")
    assert code == 2 and "holds samples.npz but no stats.json" in err
    assert (out / "samples.npz").read_bytes() == b"theirs"
    assert run_cli("render", str(cfg), "--quiet", "--save-samples", "--force")[0] == 0
    assert len(sampleset.load(out / "samples.npz")) == 96


# -- the format ------------------------------------------------------------------------
def test_the_file_loads_with_plain_numpy(paper):
    ss, _ = paper
    with np.load(ss.path) as f:                 # allow_pickle is off by default
        assert str(f["format"]) == "kdpar-samples" and int(f["version"]) == 1
        assert [str(s) for s in f["dimensions"]] == ["x", "y", "lens_u", "lens_v"]
        assert f["points"].dtype == np.float64 and f["points"].shape == (len(ss), 4)
        assert f["fake"].dtype == bool and f["subspace"].dtype == np.int32
        assert f["leaf_lo"].shape == f["leaf_hi"].shape == (len(ss.leaves), 4)
        assert int(f["width"]) == 24 and int(f["spp"]) == 4 and str(f["sampler"]) == "kdpar"


@pytest.mark.parametrize("version", sorted(sampleset.READERS))
def test_each_version_written_loads(version):
    """tests/data/samples_vN.npz: a stored file of every format version written (a kdpar
    paper-path render of defocused_edge, 12 x 8 at 2 spp, seed 5)."""
    ss = sampleset.load(DATA / f"samples_v{version}.npz")
    assert ss.version == version
    assert ss.dimensions == ("x", "y", "lens_u", "lens_v")
    assert (~ss.fake).sum() == 12 * 8 * 2
    assert ss.leaves is not None and ss.subspaces is not None and ss.error is not None
    assert ((ss.points >= ss.leaves.lo[ss.leaf]) & (ss.points < ss.leaves.hi[ss.leaf])).all()


def test_the_current_writer_writes_the_stored_layout(tmp_path):
    """The writer of the current version writes the keys, dtypes and shapes of its stored
    file (the values follow the sampler; the layout changes only with VERSION, and a new
    version stores its file beside the old ones)."""
    now = render(config(tmp_path, w=12, h=8, spp=2)).samples
    with np.load(DATA / f"samples_v{sampleset.VERSION}.npz") as stored:
        assert set(now) == set(stored.files)
        for key in now:
            assert now[key].dtype.kind == stored[key].dtype.kind, key
            assert now[key].dtype.itemsize == stored[key].dtype.itemsize or \
                now[key].dtype.kind == "U", key
            assert now[key].shape[1:] == stored[key].shape[1:], key


def test_bad_files_are_clear_errors(tmp_path, paper):
    ss, _ = paper
    bad = tmp_path / "x.npz"
    bad.write_text("{}")
    with pytest.raises(UserError, match="not a numpy .npz"):
        sampleset.load(bad)
    np.savez(bad, a=np.zeros(3))
    with pytest.raises(UserError, match="not a kdpar sample set"):
        sampleset.load(bad)
    with np.load(ss.path) as f:
        arrays = {k: f[k] for k in f.files}
    np.savez(bad, **{**arrays, "version": np.array(sampleset.VERSION + 1)})
    with pytest.raises(UserError, match=f"version {sampleset.VERSION + 1} is written by a "
                       "newer kdpar"):
        sampleset.load(bad)
    np.savez(bad, **{k: v for k, v in arrays.items() if k != "rgb"})
    with pytest.raises(UserError, match="no 'rgb'"):
        sampleset.load(bad)
    with pytest.raises(UserError, match="cannot read"):
        sampleset.load(tmp_path / "missing.npz")


def test_a_resumed_prelude_is_kept_and_its_final_tasks_record(tmp_path):
    sampler = STAGED                                      # the base pass runs as a prelude
    ck = tmp_path / "ck"
    fresh = render(config(tmp_path, sampler)).samples
    render(config(tmp_path, sampler, save=False), checkpoint=ck)
    res = render(config(tmp_path, sampler), checkpoint=ck, resume=True)
    assert res.stats["resumed_tasks"] == 0                  # final tasks had no record
    assert np.array_equal(res.samples["points"], fresh["points"])
    again = render(config(tmp_path, sampler), checkpoint=ck, resume=True)
    assert again.stats["resumed_tasks"] == again.stats["tasks"]


def test_prelude_results_checkpointed_before_an_interrupt_are_not_run_again(tmp_path,
                                                                           monkeypatch):
    from kdpar.samplers.base import PRELUDE_ID
    from kdpar.samplers.kdpar import KdparSampler

    sampler = STAGED
    ck = tmp_path / "ck"

    def interrupt(done, total, tasks_done, tasks):
        if tasks_done >= 2:                           # inside the prelude
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        render(config(tmp_path, sampler), checkpoint=ck, progress=interrupt)
    ran = []
    run_task = KdparSampler.run_task

    def counting(self, config, task, oracle):
        ran.append(task.id)
        return run_task(self, config, task, oracle)

    monkeypatch.setattr(KdparSampler, "run_task", counting)
    res = render(config(tmp_path, sampler), checkpoint=ck, resume=True)
    prelude = [i for i in ran if i >= PRELUDE_ID]
    assert len(prelude) == len(set(prelude)) > 0 and len(prelude) == \
        len(ran) - res.stats["tasks"]
    assert len(prelude) == res.stats["tasks"] - 2       # one prelude task per subspace: the
    # two checkpointed before the interrupt were kept
    assert (~res.samples["fake"]).sum() == res.stats["N_T"]


def test_an_interrupt_after_the_prelude_resumes_without_it_bit_identical(tmp_path,
                                                                         monkeypatch):
    """The final plan is not checkpointed (it repeats every base sample): a resume replans
    from the checkpointed prelude results, runs no prelude task again and gives the same
    image."""
    from kdpar.samplers.base import PRELUDE_ID
    from kdpar.samplers.kdpar import KdparSampler

    fresh = render(config(tmp_path, STAGED, save=False))
    ck = tmp_path / "ck"
    ran: list[int] = []
    run_task = KdparSampler.run_task

    def stop_at_second_final_task(self, cfg, task, oracle):
        if task.id < PRELUDE_ID and sum(i < PRELUDE_ID for i in ran) == 2:
            raise KeyboardInterrupt
        ran.append(task.id)
        return run_task(self, cfg, task, oracle)

    monkeypatch.setattr(KdparSampler, "run_task", stop_at_second_final_task)
    with pytest.raises(KeyboardInterrupt):
        render(config(tmp_path, STAGED, save=False), checkpoint=ck)
    plan = json.loads((ck / "plan.json").read_text())
    assert plan["fields"]["prelude"], "the checkpointed plan is the one before the prelude"
    ran.clear()
    monkeypatch.setattr(KdparSampler, "run_task",
                        lambda self, cfg, task, oracle: ran.append(task.id)
                        or run_task(self, cfg, task, oracle))
    res = render(config(tmp_path, STAGED, save=False), checkpoint=ck, resume=True)
    assert not any(i >= PRELUDE_ID for i in ran)
    assert res.stats["resumed_tasks"] == 2 and len(ran) == res.stats["tasks"] - 2
    assert np.array_equal(res.image, fresh.image)
    for k, v in fresh.aovs.items():
        assert np.array_equal(res.aovs[k], v), k
