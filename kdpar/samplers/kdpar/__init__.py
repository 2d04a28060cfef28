"""``sampler: {type: kdpar}``: two-level kd-tree parallel adaptive sampling (Liu et al. 2012).

Two presets (:mod:`.params`): ``default`` (the best measured, docs/quality.md) and
``paper`` (sections 4-6 as published). Path: **D** = read by the default preset's staged
path (:mod:`.base_pass`, :mod:`.staged`), **P** = by the paper's (:mod:`.refine`,
:mod:`.reconstruct`), **both**. A value given explicitly overrides the preset's.

========================  ============  ==========  =====  ========================================
parameter                 default       paper       path   meaning
========================  ============  ==========  =====  ========================================
``omega``, ``M_c``        1.0, 2^20                 both   eq. 1: N_Delta = omega N_T D / M_c + 1
``initial_fraction_min``  0.01                      both   N_I clamped to [min, max] x N_T, with at
``initial_fraction_max``  0.05                             least 8 samples per subspace
``prepare_capacity``      512                       both   U_Omega of the prepare (global) tree
``alpha_blend_prepare``   true                      both   eq. 6 blend in the prepare tree too
``budgets``               base_pass     prepare     both   eq. 9's errors: every pixel's base layer
                                                           (a parallel prelude) or the prepare tree
``budget_power``          0.5                       D      eps_i = sum over pixels of funding^power
``budget_volume_share``   0.3           0.0         both   beta: (1 - beta) eq. 9 + beta volume
``base_fraction``         0.25          0.0         D      share of spp every pixel gets up front as
                                                           its first Owen-scrambled Sobol points
``base_min``              2                         D      base points per pixel at least
``dart_mode``             sobol         poisson     both   sobol: warped per-pixel Sobol darts in
                                                           stages; poisson: §5's darts;
                                                           best_candidate: §5's loop, the
                                                           farthest of dart_tries candidates
``stages``                8                         D      rounds of sobol darts
``refine_capacity``       32            8           both   U_Omega of the sub kd-trees
``split_rule``            variation     longest     both   split across the largest variation or
                                                           along the longest dimension (metric)
``warp``                  0.25                      D      share of a pixel's darts warped to its
                                                           high-variance leaves at 4 spp (x 4/spp)
``variance_prior``        4.0                       D      a leaf's variance shrunk to its parent's
``max_factor``            16.0                      D      a pixel gets at most this x spp samples
``counts``                power_of_two  any         D      power_of_two: every pixel's count a power
                                                           of two of its sequence, doubled by its
                                                           net-half error (docs/power_of_two.md);
                                                           any: in proportion to the half-buffer
                                                           error
``funding_power``         1.0                       D      power_of_two: doublings ranked by
                                                           error^power per sample; 0.5 spreads
                                                           samples more evenly (lower FLIP on 51
                                                           of 68 rows, higher relMSE on 42;
                                                           docs/quality.md)
``nonimage_extent``       4.0                       both   pixel units a non-image dimension spans
``rho``                   0.5                       P      eq. 4 rho (and eq. 4's border width)
``dart_tries``            8                         P      Poisson candidates, then the best one
                                                           (best_candidate: its candidates)
``batch_size``            64                        P      B: Poisson darts per oracle call
``eps0``                  0.02                      both   eq. 5 guard |f - f~| / (f~ + eps0)
``alpha_blend``           true                      both   eq. 6 blend with the parent's ideal
``alpha_mode``            linear                    both   Gaussian of the volume or of its log
``feature_size``, delta   1.0, 1.0                  both   eq. 6, in mean refine-leaf volumes
``f_dep`` / ``f_mot``     true                      both   eq. 7 / 8 from the oracle's depth /
``f_strength``            1.0                              velocity: F = (1 + l F_dep)(1 + l F_mot)
``coc_min``               0.25                      both   eq. 7 CoC clamp in pixels
``anisotropic``           true                      P      §5.3 anisotropic darts
``anisotropy``            0.5                       P      stretch = min(1 + anisotropy |a|,
``max_stretch``           4.0                              max_stretch)
``border_extension``      true                      P      §5.4 border bands with fake samples
``reconstruction``        balance       paper       both   balance: each pixel from its own samples
                                                           (balance heuristic); paper: eq. 10
``noise_removal``         false         true        both   §6.1 kNN outlier removal
``outlier_k``             8                         both   group size (leader + k neighbours)
``outlier_tau``           3.0                       both   difference > tau x group variance and
``outlier_floor``         20.0                             > floor x (neighbours' mean + eps0)
``final_split_extent``    1.0                       P      nonimage_extent of the final split (§6)
``sheared``               false                     P      §6.2 eq. 10 along motion / the CoC
``shear_steps``           16                        P      time slices of a sheared leaf at most
``shear_lens``            true                      P      with ``sheared``: the lens part too
``lens_shear_steps``      4                         P      lens cells per axis at most
========================  ============  ==========  =====  ========================================

In the default path eq. 5-8 (with F_dep / F_mot) give each leaf its error for the
``error`` AOV only: the darts inside a pixel follow the leaves' luminance spread (Neyman),
the pixels' shares follow Cycles' half-buffer error, and eq. 9 shares the budget among the
subspaces by the sum of their pixels' errors (docs/sampler.md).

Stages (pure functions): :mod:`.prepare` (section 4, in ``plan``), the base pass
(:mod:`.base_pass`, a parallel prelude and ``replan``), then per subspace :mod:`.staged`
(default) or :mod:`.refine` + :mod:`.reconstruct` (paper), in ``run_task``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from kdpar.config import Config
from kdpar.dims import metric_scale
from kdpar.oracle import Oracle
from kdpar.registry import Plugin
from kdpar.samplers.base import PRELUDE_ID, Plan, Task, TaskResult
from kdpar.samplers.kdpar.base_pass import prelude_tasks, replan, run_prelude
from kdpar.samplers.kdpar.budgets import initial_samples
from kdpar.samplers.kdpar.camera import camera_of
from kdpar.samplers.kdpar.params import KdparParams
from kdpar.samplers.kdpar.prepare import Prepared, prepare
from kdpar.samplers.kdpar.reconstruct import reconstruct
from kdpar.samplers.kdpar.record import sample_record
from kdpar.samplers.kdpar.refine import refine
from kdpar.samplers.kdpar.staged import reconstruct_staged, refine_staged


def make_tasks(config: Config, prep: Prepared, dims: tuple[str, ...]) -> list[Task]:
    """One task per subspace: its box, budget, border and samples, as plain arrays."""
    p: KdparParams = config.sampler
    tree = prep.tree
    a = tree.a
    scale = metric_scale(dims, config.image.width, config.image.height, p.nonimage_extent)
    leaves = prep.leaves
    los, his = a.lo[leaves], a.hi[leaves]
    du = prep.border[:, None] / scale[None, :]
    ext_lo = np.maximum(los - du, 0.0)
    ext_hi = np.minimum(his + du, 1.0)
    have_aux = bool(np.isfinite(a.aux[:tree.n_samples, 0]).any())
    tasks = []
    for i, leaf in enumerate(leaves):
        own = a.slots[leaf, :a.nsamp[leaf]].copy()
        touch = np.nonzero(np.all((los < ext_hi[i]) & (his > ext_lo[i]), axis=1))[0]
        band = []
        for j in touch if not prep.base else ():
            if j == i:
                continue
            s = a.slots[leaves[j], :a.nsamp[leaves[j]]]
            q = a.pts[s]
            band.append(q[np.all((q >= ext_lo[i]) & (q < ext_hi[i]), axis=1)])
        data = {
            "lo": los[i].copy(), "hi": his[i].copy(),
            "budget": int(prep.final[i] - len(own)), "final": int(prep.final[i]),
            "border": float(prep.border[i]),
            "points": a.pts[own].copy(), "rgb": a.rgb[own].copy(),
            "aux": a.aux[own].copy() if have_aux else None,
            "band_points": np.concatenate(band) if band else np.zeros((0, len(dims))),
            "ideal": float(a.ideal[leaf]), "error": float(a.err[leaf]),
            "base": int(prep.base),
        }
        if prep.base:
            # the subspace evaluates its own base points (but for the prepare ones) and
            # sees its neighbours' in the band: it regenerates them, nothing is shipped
            data["prepare_ids"] = np.sort(prep.prepare_ids[own])
            data["prepare_seq"] = prep.prepare_ids[own] % prep.base
            data["budget"] = int(prep.final[i] - prep.base_counts[i])
            data["band_points"] = np.zeros((0, len(dims)))
        if prep.base:
            data["base_count"] = int(prep.base_counts[i])
        tasks.append(Task(id=i, samples=int(prep.final[i]), data=data))
    return tasks


class KdparSampler:
    def predict_tasks(self, config: Config, dimensions: tuple[str, ...]) -> int:
        """An upper bound of N_Delta before the plan (the executor starts no more workers):
        N_I of eq. 1 (:func:`.budgets.initial_samples`) over U_Omega / 2, the fewest
        samples a prepare leaf keeps after a median split."""
        p: KdparParams = config.sampler
        ini = initial_samples(config.total_samples, len(dimensions), p.omega, p.M_c,
                              p.prepare_capacity, p.initial_fraction_min,
                              p.initial_fraction_max)
        return max(1, -(-2 * ini.n_initial // ini.capacity))

    def plan(self, config: Config, oracle: Oracle) -> Plan:
        dims = tuple(oracle.dimensions)
        p: KdparParams = config.sampler
        prep = prepare(config, oracle)
        tasks = make_tasks(config, prep, dims)
        n_t = config.total_samples
        final = prep.final
        stats = {
            "N_Delta": len(tasks), "N_I": prep.n_initial, "N_I_over_N_T": prep.n_initial / n_t,
            "prepare_capacity_used": prep.capacity, "flat_budgets": prep.flat,
            "budgets": {"min": int(final.min()), "median": float(np.median(final)),
                        "max": int(final.max())},
            "prepare_rejected_candidates": prep.tree.count("rejected"),
            "prepare_fallback_darts": prep.tree.count("fallback"),
            "prepare_darts": prep.tree.darts,
            "prepare_min_distance_ratio": _finite_or_none(prep.tree.min_distance_ratio),
            "prepare_s": prep.seconds,
        }
        if p.budgets == "base_pass":                   # eq. 9 after the base pass
            return Plan(tasks=[], prelude=prelude_tasks(tasks), evaluations=prep.evaluations,
                        stats=stats, sanitized=prep.sanitized)
        return Plan(tasks=tasks, evaluations=prep.evaluations, stats=stats,
                    sanitized=prep.sanitized)

    def replan(self, config: Config, oracle: Oracle, plan: Plan,
               prelude: list[TaskResult]) -> Plan:
        return replan(config, plan, prelude, len(oracle.dimensions))

    def run_task(self, config: Config, task: Task, oracle: Oracle) -> TaskResult:
        if task.id >= PRELUDE_ID:
            return run_prelude(config, task, oracle)
        t0 = time.perf_counter()
        dims = tuple(oracle.dimensions)
        tdim = dims.index("t") if "t" in dims else -1
        if config.sampler.staged:
            st_ref = refine_staged(config, task, oracle)
            t1 = time.perf_counter()
            window, channels, st = reconstruct_staged(config, st_ref, int(task.data["base"]))
            t2 = time.perf_counter()
            outliers = st.pop("outlier_samples")     # reconstruct_staged's, for sample_record
            channels["subspace"] = np.where(channels["weight"] > 0, float(task.id), -np.inf)
            base = task.data.get("prelude_rgb")
            real = int(len(task.data.get("points", ())) + (len(base) if base is not None else 0)
                       + st_ref.evaluations)
            stats = {**st, "fake_samples": 0, "rejected_candidates": 0, "fallback_darts": 0,
                     "darts": 0, "partial_samples": st_ref.partial,
                     "tree_bytes": st_ref.tree.nbytes(),
                     "refine_s": t1 - t0, "reconstruct_s": t2 - t1, "real_samples": real}
            return TaskResult(id=task.id, window=window, channels=channels, samples=real,
                              evaluations=st_ref.evaluations, seconds=t2 - t0, stats=stats,
                              sanitized=st_ref.sanitized, max_channels=("subspace",),
                              sample_record=sample_record(st_ref.tree, outliers)
                              if config.output.save_samples else None)
        ref = refine(config, task, oracle)
        t1 = time.perf_counter()
        ldim = dims.index("lens_u") if "lens_u" in dims else -1
        window, channels, st = reconstruct(config, ref.tree, np.asarray(task.data["lo"]),
                                           np.asarray(task.data["hi"]), tdim, ldim,
                                           camera_of(oracle))
        t2 = time.perf_counter()
        outliers = st.pop("outlier_samples")     # reconstruct's, for sample_record
        channels["subspace"] = np.where(channels["weight"] > 0, float(task.id), -np.inf)
        real = int(len(task.data["points"]) + ref.evaluations)
        stats = {**st, "fake_samples": ref.fake,
                 "rejected_candidates": ref.tree.count("rejected"),
                 "fallback_darts": ref.tree.count("fallback"), "darts": ref.tree.darts,
                 "tree_bytes": ref.tree.nbytes(),
                 "min_distance_ratio": _finite_or_none(ref.tree.min_distance_ratio),
                 "refine_s": t1 - t0, "reconstruct_s": t2 - t1, "real_samples": real}
        return TaskResult(id=task.id, window=window, channels=channels, samples=real,
                          evaluations=ref.evaluations, seconds=t2 - t0, stats=stats,
                          sanitized=ref.sanitized, max_channels=("subspace",),
                          sample_record=sample_record(ref.tree, outliers, err_per_volume=True)
                          if config.output.save_samples else None)

    def combine_stats(self, results: list[TaskResult], plan: Plan) -> dict:
        s = dict(plan.stats)

        def total(key):
            return int(sum(r.stats.get(key, 0) for r in results))

        s.update({
            "fake_samples": total("fake_samples"),
            "rejected_candidates": total("rejected_candidates")
            + s.get("prepare_rejected_candidates", 0),
            "fallback_darts": total("fallback_darts") + s.get("prepare_fallback_darts", 0),
            "darts": total("darts") + s.get("prepare_darts", 0),
            # the sub kd-trees' arrays (allocated, not only used) over N_T, as if every
            # subspace were held at once (a worker holds one at a time), and the largest
            "tree_bytes_per_sample": total("tree_bytes") / max(1, total("real_samples")),
            "tree_bytes_max": max((int(r.stats.get("tree_bytes", 0)) for r in results),
                                  default=0),
            "outliers_removed": total("outliers_removed"),
            # counts: power_of_two: samples outside whole doublings (not a 2^m prefix)
            "partial_samples": total("partial_samples"),
            "leaves": total("leaves"),
            "max_depth": max((r.stats.get("max_depth", 0) for r in results), default=0),
            "real_samples": total("real_samples"),
            "stages_s": {"prepare": s.get("prepare_s", 0.0),
                         "refine": float(sum(r.stats.get("refine_s", 0.0) for r in results)),
                         "reconstruct": float(sum(r.stats.get("reconstruct_s", 0.0)
                                                  for r in results))},
        })
        # the Poisson property the darts reached (none for stratified Sobol darts)
        ratios = [v for v in [s.get("prepare_min_distance_ratio")]
                  + [r.stats.get("min_distance_ratio") for r in results] if v is not None]
        s["min_distance_ratio"] = min(ratios) if ratios else None
        s["fallback_share"] = s["fallback_darts"] / s["darts"] if s["darts"] else None
        return s


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


PLUGIN = Plugin("kdpar", KdparParams, lambda config: KdparSampler())
