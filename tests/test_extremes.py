"""The extremes matrix: numerical and size extremes for every sampler, with the closed-form
oracle and the analytic tracer.

Every case renders (serial, in this process), writes the outputs and reads the EXR back,
then checks: the exact sample count (N_T), no NaN anywhere in the EXR and no Inf except
in Z where the primary ray misses (the tracer scenes are enclosed in a sphere, so Z must
be finite in every pixel that has a sample, and every sampler but ``random`` gives every
pixel one), the sanitised counts of a misbehaving oracle, and the error against
the exact image within the case's bound where one exists: ``3 / spp`` in relMSE for the
closed-form integrands (an unbiased estimator of a pixel value in [0.05, 1] has an expected
relMSE of at most 2.6 / spp: a loose bound that still catches misplaced or lost samples,
which score 10-50000x it), and exactness for flat images. A hang is caught by
``faulthandler`` after a generous limit (about 10x the case's expected time: it is hang
detection, not a speed test), which dumps the stacks and ends the run.

The whole matrix carries the ``extremes`` marker (``.ci/run`` runs it); the cases in
:data:`FAST` also run in the default suite. kdpar cases that fail today because of the
sampler's internals (owned by its author) are ``xfail(strict=True, reason="kdpar
sampler: lead")``.
"""

from __future__ import annotations

import faulthandler
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest

from kdpar import registry
from kdpar.config import PluginParams
from kdpar.config.load import validate_config
from kdpar.errors import UserError
from kdpar.io.exr import read_exr
from kdpar.metrics import relmse
from kdpar.oracle import OracleResult
from kdpar.registry import Plugin
from kdpar.render import render, write_outputs

SAMPLERS = tuple(registry.names("sampler"))   # every sampler, new ones included
# samplers without a per-pixel sample guarantee (global point sets): a pixel may get none
GLOBAL = {"random", "mdas", "mdas_iso"}
HANG_S = 240.0          # per case: ~10x the slowest case on this 2-core machine under load
BOUND = 3.0             # relMSE x spp (see the module docstring)
LEAD = "kdpar sampler: lead"


# -- test oracles: pure functions of the point ---------------------------------------------

DIMS = {2: ("x", "y"), 3: ("x", "y", "t"), 4: ("x", "y", "lens_u", "lens_v"),
        5: ("x", "y", "t", "lens_u", "lens_v"),
        7: ("x", "y", "t", "lens_u", "lens_v", "light_u", "light_v")}


class _Params(PluginParams):
    type: Literal["extreme"] = "extreme"
    mode: Literal["firefly", "bad", "black", "constant"] = "bad"
    dims: int = 2


class _ExtremeOracle:
    """``firefly``: 1e6 on a sliver of x of width 1e-4 (a single bright feature), 0.2
    elsewhere; ``bad``: NaN, +Inf, -Inf and negative values on four slivers; ``black``,
    ``constant``: 0 and 0.37 everywhere (exact images known)."""

    provides_aux = False

    def __init__(self, params: _Params):
        self.params = params
        self.dimensions = DIMS[params.dims]

    def evaluate(self, points, want_aux=False):
        x = points[:, 0]
        mode = self.params.mode
        rgb = np.full((len(points), 3), 0.0 if mode == "black" else 0.37 if
                      mode == "constant" else 0.2)
        if mode == "firefly":
            rgb[(x > 0.5) & (x < 0.5001)] = 1e6
        elif mode == "bad":
            for lo, value in ((0.1, np.nan), (0.3, np.inf), (0.5, -np.inf), (0.7, -1.0)):
                rgb[(x > lo) & (x < lo + 0.05), 1] = value
        return OracleResult(rgb)

    def referenced_files(self):
        return []

    def close(self):
        pass


class _ExactExtremeOracle(_ExtremeOracle):
    """The flat modes, whose exact image is known."""

    def exact_image(self, width, height):
        return np.full((height, width, 3), 0.0 if self.params.mode == "black" else 0.37)


def _build(config):
    cls = _ExactExtremeOracle if config.oracle.mode in ("black", "constant") else _ExtremeOracle
    return cls(config.oracle)


@pytest.fixture(autouse=True, scope="module")
def _extreme_oracle():
    with registry.registered("oracle", Plugin("extreme", _Params, _build)):
        yield


# -- scenes for the analytic tracer -------------------------------------------------------

def tracer_scene(moving: bool = False, lens: bool = False, light: bool = False,
                 at_focus: bool = False, static_t: bool = False) -> str:
    """A small scene whose dimensions are x, y plus t / lens / light as asked, enclosed in
    a large sphere so that every primary ray hits something."""
    cam = "camera: {position: [0, 1, 5], look_at: [0, 0.5, 0], fov: 40"
    if lens:
        cam += ", aperture: 0.08, focus_distance: 5"
    cam += "}\n"
    v = ", velocity: [0.6, 0, 0]" if moving else ""
    objects = [f"  - {{type: sphere, center: [0, 0.5, 0], radius: 0.5, material: red{v}}}",
               "  - {type: plane, point: [0, 0, 0], normal: [0, 1, 0], material: grey}",
               "  - {type: sphere, center: [0, 0, 0], radius: 40, material: grey}"]
    if at_focus:  # a sphere whose nearest point is exactly at the focus distance
        objects.append("  - {type: sphere, center: [0.6, 1, -0.3], radius: 0.3, "
                       "material: grey}")
    if static_t:  # t exists (something moves, far behind the camera), the view is static
        objects.append("  - {type: sphere, center: [0, 0, 30], radius: 0.1, material: grey, "
                       "velocity: [0.1, 0, 0]}")
    lights = ["  - {type: point, position: [3, 5, 4], intensity: [40, 40, 40]}"]
    if light:
        lights.append("  - {type: area, corner: [-0.5, 3, -0.5], edge_u: [1, 0, 0], "
                      "edge_v: [0, 0, 1], radiance: [8, 8, 8]}")
    return (cam + "background: [0.05, 0.06, 0.09]\nmaterials:\n"
            "  red: {type: diffuse, color: [0.8, 0.15, 0.1]}\n"
            "  grey: {type: diffuse, color: [0.6, 0.6, 0.6]}\n"
            "objects:\n" + "\n".join(objects) + "\nlights:\n" + "\n".join(lights) + "\n")


TRACER_DIMS = {  # flags -> dimension count: every combination the tracer can produce
    "xy": ({}, 2), "t": ({"moving": True}, 3), "lens": ({"lens": True}, 4),
    "light": ({"light": True}, 4), "t+lens": ({"moving": True, "lens": True}, 5),
    "t+light": ({"moving": True, "light": True}, 5),
    "lens+light": ({"lens": True, "light": True}, 6),
    "t+lens+light": ({"moving": True, "lens": True, "light": True}, 7),
}


# -- cases --------------------------------------------------------------------------------

@dataclass
class Case:
    id: str
    raw: dict[str, Any]
    scene: str | None = None
    bound: float | None = None            # relMSE against the exact image
    exact_tol: float | None = None        # max |image - exact| (flat images)
    sanitized: bool = False               # the oracle returns bad values on purpose
    enclosed: bool = False                # Z must be finite everywhere
    marks: list = field(default_factory=list)


def raw_config(oracle: dict, w: int, h: int, spp: int, sampler: str | dict,
               seed: int = 0) -> dict[str, Any]:
    s = {"type": sampler} if isinstance(sampler, str) else dict(sampler)
    return {"oracle": oracle, "image": {"width": w, "height": h}, "samples": {"spp": spp},
            "sampler": s, "executor": {"type": "serial"}, "output": {"dir": "out"},
            "seed": seed}


# kdpar cases that fail today, for reasons inside the sampler (its author's):
# * N_T below 2 x refine_capacity (16) is refused ("too small for kdpar");
# * some pixels get no sample (so their Z is inf and their value comes from a neighbouring
#   leaf) in the enclosed tracer scenes.
KDPAR_FAILING: set[str] = set()   # none since the default preset (base layer, base pass)
# other owners' samplers that fail a case today
# mdas_iso's plain leaf integration of a 15 or 60-sample tree on 3x5 pixels: x (3 pixels in
# the metric, shorter than a non-image dimension's nonimage_extent = 4) is split last, so a
# leaf's sample covers a whole row (relMSE 1.6-9.6 at 1 spp over seeds 0-7; README "Limits")
OTHERS_FAILING = {
    "mdas_iso-soft_shadow-3x5-1spp": "mdas_iso: a leaf spans its row at 15 samples",
    "mdas_iso-soft_shadow-3x5-4spp": "mdas_iso: a leaf spans its row at 60 samples",
}


def size_cases() -> list[Case]:
    out = []
    for sampler in SAMPLERS:
        for name in ("edge", "soft_shadow"):
            for w, h in ((1, 1), (1, 4096), (4096, 1), (3, 5)):
                for spp in (1, 4):
                    out.append(Case(f"{sampler}-{name}-{w}x{h}-{spp}spp",
                                    raw_config({"type": "function", "name": name}, w, h, spp,
                                               sampler),
                                    bound=BOUND / spp if w * h > 1 else None))
        out.append(Case(f"{sampler}-edge-4x4-1024spp",
                        raw_config({"type": "function", "name": "edge"}, 4, 4, 1024, sampler),
                        bound=BOUND / 1024))
        out.append(Case(f"{sampler}-gaussian-2x2-65536spp",
                        raw_config({"type": "function", "name": "gaussian"}, 2, 2, 65536,
                                   sampler), bound=BOUND / 65536))
    return out


def dimension_cases() -> list[Case]:
    out = []
    for sampler in SAMPLERS:
        for name, (flags, d) in TRACER_DIMS.items():
            out.append(Case(f"{sampler}-tracer-{name}-D{d}",
                            raw_config({"type": "analytic"}, 16, 12, 4, sampler),
                            scene=tracer_scene(**flags), enclosed=True))
        for n, fn in (("moving_edge", "D3"), ("defocused_edge", "D4")):
            out.append(Case(f"{sampler}-function-{n}-{fn}",
                            raw_config({"type": "function", "name": n}, 16, 16, 8, sampler),
                            bound=BOUND / 8))
    return out


def kdpar_parameter_cases() -> list[Case]:
    out = []
    for omega in (0.0, 1.0):
        for rho in (0.5, 0.75, 0.95):
            for cap, prep, batch in ((2, 8, 1), (64, 4096, 4096)):
                p = {"type": "kdpar", "omega": omega, "rho": rho, "refine_capacity": cap,
                     "prepare_capacity": prep, "batch_size": batch}
                out.append(Case(f"kdpar-omega{omega:g}-rho{rho}-U{cap}-{prep}-B{batch}",
                                raw_config({"type": "function", "name": "soft_shadow"}, 16,
                                           16, 8, p), bound=BOUND / 8))
    return out


def scene_cases() -> list[Case]:
    out = []
    for sampler in SAMPLERS:
        for mode, d in (("black", 2), ("constant", 4), ("constant", 7)):
            out.append(Case(f"{sampler}-{mode}-D{d}",
                            raw_config({"type": "extreme", "mode": mode, "dims": d}, 9, 7, 4,
                                       sampler), exact_tol=1e-12))
        out.append(Case(f"{sampler}-firefly",
                        raw_config({"type": "extreme", "mode": "firefly"}, 16, 16, 4,
                                   sampler)))
        out.append(Case(f"{sampler}-nan-inf-negative",
                        raw_config({"type": "extreme", "mode": "bad", "dims": 3}, 16, 16, 4,
                                   sampler), sanitized=True))
        out.append(Case(f"{sampler}-point-at-focus",
                        raw_config({"type": "analytic"}, 16, 12, 4, sampler),
                        scene=tracer_scene(lens=True, at_focus=True), enclosed=True))
        out.append(Case(f"{sampler}-static-with-t",
                        raw_config({"type": "analytic"}, 16, 12, 4, sampler),
                        scene=tracer_scene(static_t=True), enclosed=True))
    return out


ALL = size_cases() + dimension_cases() + kdpar_parameter_cases() + scene_cases()
# the default suite's subset: one of each kind, cheap
FAST = {"sobol-edge-3x5-1spp", "kdpar-edge-3x5-4spp", "random-edge-4096x1-1spp",
        "stratified-soft_shadow-1x4096-4spp", "sobol-tracer-t+lens+light-D7",
        "kdpar-tracer-t+lens-D5", "kdpar-omega1-rho0.95-U2-8-B1", "kdpar-constant-D4",
        "random-nan-inf-negative", "kdpar-firefly", "sobol-point-at-focus",
        "kdpar-static-with-t", "kdpar-edge-1x1-1spp"}


def _params() -> list:
    out = []
    for c in ALL:
        marks = [] if c.id in FAST else [pytest.mark.extremes]
        if c.id in KDPAR_FAILING:
            marks.append(pytest.mark.xfail(strict=True, reason=LEAD))
        elif c.id in OTHERS_FAILING:
            marks.append(pytest.mark.xfail(strict=True, reason=OTHERS_FAILING[c.id]))
        out.append(pytest.param(c, id=c.id, marks=marks))
    return out


def test_the_fast_subset_and_the_failing_list_name_existing_cases():
    ids = [c.id for c in ALL]
    assert len(ids) == len(set(ids)) and FAST <= set(ids) and KDPAR_FAILING <= set(ids)
    assert set(OTHERS_FAILING) <= set(ids)


@pytest.mark.parametrize("case", _params())
def test_extreme_case(case: Case, tmp_path: Path):
    raw = dict(case.raw)
    raw["output"] = {"dir": str(tmp_path / "out")}
    if case.scene is not None:
        (tmp_path / "scene.yaml").write_text(case.scene)
        raw["scene"] = str(tmp_path / "scene.yaml")
    faulthandler.dump_traceback_later(HANG_S, exit=True)
    try:
        config = validate_config(raw)
        try:
            result = render(config)
        except UserError as exc:
            pytest.fail(f"refused: {exc}")
        write_outputs(result, tmp_path / "out")
    finally:
        faulthandler.cancel_dump_traceback_later()
    s = result.stats
    n_t = config.total_samples
    assert s["samples"] == n_t and s["oracle_evaluations"] >= n_t
    rgb, chans, _ = read_exr(tmp_path / "out" / "image.exr")
    assert np.isfinite(rgb).all() and rgb.min() >= 0
    for name, ch in chans.items():
        if name == "Z":
            assert not np.isnan(ch).any()
            if case.enclosed:
                sampled = chans["spp"] > 0
                if config.sampler.type not in GLOBAL:
                    assert sampled.all(), f"{int((~sampled).sum())} pixels without a sample"
                bad = np.isinf(ch) & sampled
                assert not bad.any(), f"{int(bad.sum())} sampled pixels with inf Z"
        else:
            assert np.isfinite(ch).all(), name
    assert int(chans["spp"].sum()) == n_t
    if case.sanitized:
        assert all(s["sanitized"][k] > 0 for k in ("nan", "inf", "negative"))
        assert sum(s["sanitized"].values()) <= n_t
    else:
        assert s["sanitized"] == {"nan": 0, "inf": 0, "negative": 0}
    assert s["nonfinite_aovs"] == {}
    if case.bound is not None or case.exact_tol is not None:
        exact = result.stats["reference"] == "exact"
        assert exact, "a bounded case needs an oracle with an exact image"
        from kdpar import worker

        oracle = worker.build_oracle(config)
        truth = oracle.exact_image(config.image.width, config.image.height)
        if case.exact_tol is not None:
            # random leaves the pixels that got no sample black (documented): judge the rest
            sampled = chans["spp"] > 0 if config.sampler.type == "random" else slice(None)
            assert np.max(np.abs(result.image - truth)[sampled]) <= case.exact_tol
        if case.bound is not None:
            err = relmse(result.image, truth)
            assert math.isfinite(err) and err <= case.bound, err


# -- the kdpar tree at its own extremes (duplicate coordinates, tiny volumes) -------------

def _tree(d: int, cap: int, pts: np.ndarray):
    from kdpar.samplers.kdpar.layout import REAL
    from kdpar.samplers.kdpar.params import KdparParams, kernel_params
    from kdpar.samplers.kdpar.tree import Tree

    params = KdparParams()
    scale = np.full(d, params.nonimage_extent)
    scale[:2] = (32, 32)
    tree = Tree(np.zeros(d), np.ones(d), cap, scale, kernel_params(params, cap, 32, 32, None,
                                                                    -1, False))
    v = np.where(pts[:, 0] < 0.5, 1.0, 0.05)
    tree.add_samples(pts, REAL, np.repeat(v[:, None], 3, axis=1))
    tree.refresh()
    return tree


@pytest.mark.parametrize("d", [2, 7])
def test_duplicate_sample_coordinates_keep_the_tree_valid(d):
    """Coincident samples cannot be split apart (zero-width splits are refused): their
    leaf may hold more than U (``slots`` widens), the other samples are split off them,
    the invariants still hold and darts still go in."""
    rng = np.random.default_rng(1)
    pts = np.concatenate([np.full((40, d), 0.3), rng.random((20, d))])
    tree = _tree(d, 4, pts)
    assert (tree.leaf_of_samples() >= 0).all(), "a sample is in no leaf"
    tree.check()
    leaves = tree.leaves()
    assert tree.a.nsamp[leaves].max() >= 40 and (tree.a.nsamp[leaves] <= 40 + 4).all()
    idx, darts = tree.throw(16, 7)     # one dart per leaf on the heap (every leaf, once)
    assert len(idx) == min(16, len(leaves)) and np.isfinite(darts).all()
    tree.store(idx, np.full((len(idx), 3), 0.5), None)
    tree.check()
    assert np.isfinite(tree.a.err[tree.leaves()]).all()
    thrown = len(idx)
    for seed in range(8, 14):          # rounds of darts around the coincident samples
        idx, darts = tree.throw(16, seed)
        assert len(idx) >= 1 and np.isfinite(darts).all()
        thrown += len(idx)
        tree.store(idx, np.full((len(idx), 3), 0.5), None)
    tree.check()
    assert tree.n_samples == 60 + thrown
    assert tree.a.nsamp[tree.leaves()].max() >= 40      # still together, in one leaf


@pytest.mark.parametrize("d", [2, 7])
def test_a_full_row_of_coincident_samples_widens_for_darts_and_fake_samples(d):
    """U + 1 coincident samples fill their leaf's row of ``slots`` exactly: the next dart
    (``throw``) and the next fake sample (``fill_band``) into that leaf widen it and go in,
    with exact counts."""
    from kdpar.samplers.kdpar.layout import LOCATION

    tree = _tree(d, 4, np.full((5, d), 0.3))
    assert tree.a.slots.shape[1] == 5 and tree.a.nsamp[0] == 5
    idx, darts = tree.throw(1, 3)
    assert len(idx) == 1 and tree.a.slots.shape[1] == 10
    tree.store(idx, np.full((1, 3), 0.5), None)
    tree.check()
    tree = _tree(d, 4, np.full((5, d), 0.3))
    tree.fill_band(np.full((1, d), 0.25), np.full((1, d), 0.35), 3, 1e-9, 5)
    assert tree.n_samples == 8 and (tree.a.kind[5:8] == LOCATION).all()
    assert tree.a.slots.shape[1] == 10
    tree.check()


def test_node_volumes_far_below_1e300_use_log_volumes():
    """Samples at x = 2^-k (k up to 1060) split the corner leaf down to a width of about
    2^-1000: its unit volume is below 1e-300, and errors and radii must stay finite."""
    k = np.arange(1, 1061, dtype=np.float64)
    rng = np.random.default_rng(2)
    pts = np.stack([2.0 ** -k, rng.random(len(k))], axis=1)
    tree = _tree(2, 2, pts)
    tree.check()
    leaves = tree.leaves()
    vol = np.prod(tree.a.hi[leaves] - tree.a.lo[leaves], axis=1)
    assert vol.min() < 1e-300
    assert np.isfinite(tree.a.err[leaves]).all()
    idx, darts = tree.throw(32, 3)
    assert len(idx) == 32 and np.isfinite(darts).all()
    assert ((darts >= 0) & (darts <= 1)).all()
