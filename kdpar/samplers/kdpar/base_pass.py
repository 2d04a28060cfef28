"""The base pass: every subspace's base layer, evaluated in parallel, then eq. 9's budgets.

Eq. 9 shares the samples among the subspaces by their errors, and the prepare stage sees
only 1-5 % of N_T: measured, budgets from those few samples lose up to 8x against
``pixel_adaptive`` on thin features (spike, 64 x 64 at 64 spp), whose band budgets come
from a first pass over every pixel. So the default plan has a *prelude*: one task per
subspace evaluates its base points (:mod:`.base_layer`; the prepare stage's are already
done), in parallel like any task. :func:`replan` then gives each pixel the funding error
Cycles' scheme gives it (the relMSE-weighted difference of its mean to its half buffers,
dilated over the whole image: :mod:`kdpar.samplers.pixel_adaptive`), makes a subspace's
error eq. 9's ``eps_i`` the sum over its pixels, and hands every subspace its base samples,
its budget and the first-pass funding of its pixels (with a ring of errors around them, so
that the refine stages can dilate across its edges).
"""

from __future__ import annotations

import math

import numpy as np

from kdpar import sanitize
from kdpar.config import Config
from kdpar.oracle import Oracle
from kdpar.samplers.base import PRELUDE_ID, Plan, Task, TaskResult
from kdpar.samplers.kdpar.budgets import subspace_budgets
from kdpar.samplers.kdpar.evaluate import evaluate
from kdpar.samplers.kdpar.params import KdparParams
from kdpar.samplers.kdpar.staged import HALO, own_base_points, pixel_window

BATCH = 1 << 16
FIRST_DILATION = 5    # the first round's window, as pixel_adaptive's


def prelude_tasks(tasks: list[Task]) -> list[Task]:
    """The prelude of a plan whose subspaces are ``tasks`` (their data as the final tasks
    will need it, but for the base samples and the budgets). A prelude task's size is its
    subspace's estimated base points (:func:`.prepare.prepare`): the schedule's order and
    the progress line; the samples counted are those it evaluates."""
    return [Task(id=PRELUDE_ID + t.id, samples=max(0, int(t.data["base_count"])
                                                    - len(t.data["points"])),
                 data={**t.data, "subspace": t.id})
            for t in tasks]


def run_prelude(config: Config, task: Task, oracle: Oracle) -> TaskResult:
    """Evaluate one subspace's base points (but for the prepare stage's)."""
    p: KdparParams = config.sampler
    w, h = config.image.width, config.image.height
    d = len(oracle.dimensions)
    want_aux = p.wants_aux and oracle.provides_aux
    pts, seq = own_base_points(task, w, h, d, config.seed)
    counts = sanitize.empty_counts()
    rgb = np.zeros((len(pts), 3))
    aux = np.full((len(pts), 4), np.nan) if want_aux else None
    for k in range(0, len(pts), BATCH):
        r, x = evaluate(oracle, pts[k:k + BATCH], want_aux, config.samples.strict, counts)
        rgb[k:k + BATCH] = r
        if aux is not None and x is not None:
            aux[k:k + BATCH] = x
    # not the points: the final task makes them again (own_base_points is a pure function
    # of the task), so they do not travel to this process, into the checkpoint and back
    # (48 of 112 bytes a sample in 6-D); replan needs only their pixels
    payload = {"pix": pixel_of(pts, w, h), "rgb": rgb, "seq": seq}
    if aux is not None:
        payload["aux"] = aux
    return TaskResult(id=task.id, window=(0, 0, 0, 0), channels={}, samples=len(pts),
                      evaluations=len(pts), sanitized=counts, payload=payload)


def base_pixels(task: Task, result: TaskResult, d: int, w: int, h: int) -> np.ndarray:
    """The pixels of a subspace's whole base layer, in the order of
    :func:`.staged.base_values`: its prepare samples', then its prelude task's."""
    return np.concatenate([pixel_of(np.asarray(task.data["points"]).reshape(-1, d), w, h),
                           result.payload["pix"]])


def pixel_of(pts: np.ndarray, w: int, h: int) -> np.ndarray:
    """Flat pixel index (row-major) of each point."""
    col = np.minimum((pts[:, 0] * w).astype(np.int64), w - 1)
    row = np.minimum((pts[:, 1] * h).astype(np.int64), h - 1)
    return row * w + col


def first_pass(config: Config, prelude: list[Task], results: dict[int, TaskResult],
               pixels: list[np.ndarray], b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel's samples, first-pass error and funding over the whole image
    (``pixel_adaptive``'s estimate and dilation, from the base layer's ``b`` points per
    pixel): ``pixels[l]`` are the pixels of subspace ``prelude[l]``'s base layer
    (:func:`base_pixels`; its prepare samples, then ``results``' prelude samples)."""
    from kdpar.metrics import RELMSE_EPS
    from kdpar.samplers.kdpar._first_pass import first_pass_errors
    from kdpar.samplers.pixel_adaptive import PixelAdaptiveParams, funding_error

    w, h = config.image.width, config.image.height
    pa = PixelAdaptiveParams(type="pixel_adaptive")
    parts = []
    for lay, (t, pix) in enumerate(zip(prelude, pixels, strict=True)):
        m = len(t.data["prepare_seq"])
        pay = results[t.id].payload
        parts += [(lay, pix[:m], np.asarray(t.data["rgb"], np.float64).reshape(-1, 3),
                   np.asarray(t.data["prepare_seq"], np.int64)),
                  (lay, pix[m:], pay["rgb"], pay["seq"])]
    n, err = first_pass_errors(parts, w * h, pa.splits, pa.weighting == "relmse", RELMSE_EPS)
    return n, err, funding_error(err, n, max(b, 1), w, pa, FIRST_DILATION)


def replan(config: Config, plan: Plan, results: list[TaskResult], d: int) -> Plan:
    """The final plan: eq. 9 budgets from the base pass (see the module docstring)."""
    p: KdparParams = config.sampler
    w, h = config.image.width, config.image.height
    by_id = {r.id: r for r in results}
    prelude = sorted(plan.prelude, key=lambda t: t.id)
    pixels = [base_pixels(t, by_id[t.id], d, w, h) for t in prelude]
    b = int(prelude[0].data["base"]) if prelude else 1
    n, err, fund = first_pass(config, prelude, by_id, pixels, b)
    count = n.astype(np.float64)
    # a pixel of error e ends up with samples in proportion to about sqrt(e) (Neyman's
    # allocation, which pixel_adaptive's rounds approach as each pixel's error falls with
    # its samples): eq. 9's eps_i is what the subspace's pixels will ask for in the end
    need = np.sqrt(fund) ** (2.0 * p.budget_power) / np.maximum(count, 1)
    eps = np.array([need[pix].sum() for pix in pixels])
    vols = np.array([float(np.prod(np.asarray(t.data["hi"]) - np.asarray(t.data["lo"])))
                     for t in prelude])
    initial = np.array([len(pix) for pix in pixels], np.int64)
    final, raw, flat = subspace_budgets(eps, vols, initial, config.total_samples,
                                        int(plan.stats.get("prepare_capacity_used", 1)),
                                        p.budget_volume_share)
    halo = np.pad(err.reshape(h, w), HALO)
    grid_fund = fund.reshape(h, w)
    tasks = []
    for i, t in enumerate(prelude):
        y0, y1, x0, x1 = pixel_window(np.asarray(t.data["lo"]), np.asarray(t.data["hi"]), w, h)
        # the prepare points and ids stay: the task makes its base points again from them;
        # its base layer's values go on as they came (.staged.base_values joins them)
        pay = by_id[t.id].payload
        data = {k: v for k, v in t.data.items() if k not in ("subspace", "band_points")}
        data.update({
            "final": int(final[i]), "budget": int(final[i] - initial[i]),
            "prelude_rgb": pay["rgb"], "prelude_seq": pay["seq"],
            "prelude_aux": pay.get("aux"),
            "funding": grid_fund[y0:y1, x0:x1].copy(),
            "halo": halo[y0:y1 + 2 * HALO, x0:x1 + 2 * HALO].copy(),
        })
        tasks.append(Task(id=int(t.data["subspace"]), samples=int(final[i]), data=data,
                          done_before=int(initial[i])))
    sanitized = sanitize.empty_counts()
    sanitize.add_counts(sanitized, plan.sanitized)
    for r in results:
        sanitize.add_counts(sanitized, r.sanitized)
    stats = dict(plan.stats)
    stats.update({
        "flat_budgets": bool(flat),
        "budgets": {"min": int(final.min()), "median": float(np.median(final)),
                    "max": int(final.max())},
        "base_spp": b, "base_samples": int(initial.sum()),
        "first_pass_relmse_estimate": float(err.mean()) if len(err) else 0.0,
        "eq9_raw_min": float(raw.min()) if len(raw) else 0.0,
    })
    if not math.isfinite(stats["first_pass_relmse_estimate"]):
        stats["first_pass_relmse_estimate"] = None
    return Plan(tasks=tasks, evaluations=plan.evaluations + sum(r.evaluations for r in results),
                stats=stats, sanitized=sanitized)
