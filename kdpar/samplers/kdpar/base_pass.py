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


def base_samples(task: Task, result: TaskResult, d: int, w: int, h: int
                 ) -> dict[str, np.ndarray]:
    """A subspace's whole base layer, its prepare samples and then the prelude's: their
    pixels, values, sequence indices and aux data (the points: :func:`.staged.base_points`)."""
    data, pay = task.data, result.payload
    aux_p = data.get("aux")
    aux = None
    if "aux" in pay:
        aux = np.concatenate([aux_p if aux_p is not None else
                              np.full((len(data["points"]), 4), np.nan), pay["aux"]])
    return {"pix": np.concatenate([pixel_of(np.asarray(data["points"]).reshape(-1, d), w, h),
                                   pay["pix"]]),
            "rgb": np.concatenate([np.asarray(data["rgb"]).reshape(-1, 3), pay["rgb"]]),
            "seq": np.concatenate([np.asarray(data["prepare_seq"], np.int64), pay["seq"]]),
            "aux": aux}


def pixel_of(pts: np.ndarray, w: int, h: int) -> np.ndarray:
    """Flat pixel index (row-major) of each point."""
    col = np.minimum((pts[:, 0] * w).astype(np.int64), w - 1)
    row = np.minimum((pts[:, 1] * h).astype(np.int64), h - 1)
    return row * w + col


def first_pass(config: Config, layers: list[dict[str, np.ndarray]], b: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel's first-pass error and funding over the whole image (``pixel_adaptive``'s
    estimate and dilation, from the base layer's ``b`` points per pixel)."""
    from kdpar.samplers.allocation import PixelSums
    from kdpar.samplers.pixel_adaptive import PixelAdaptiveParams, funding_error, pixel_error

    w, h = config.image.width, config.image.height
    sums = PixelSums.empty(0, h, w)
    for layer in layers:
        depth = layer["aux"][:, 0] if layer["aux"] is not None else None
        flat = layer["pix"]
        if len(flat) == 0:
            continue
        # each layer's sums over the pixel window it touches (not the whole image: 37
        # bincounts of W x H per subspace cost 0.15 us a sample at 512 x 512; nor its whole
        # rows, which a tall subspace makes the whole image), added in at that window: the
        # same additions, in the same order, as adding them over the whole image
        row, col = np.divmod(flat, w)
        r0, r1 = int(row.min()), int(row.max()) + 1
        c0, c1 = int(col.min()), int(col.max()) + 1
        band = PixelSums.empty(0, r1 - r0, c1 - c0, sums.n_half.shape[1])
        band.add((row - r0) * (c1 - c0) + (col - c0), layer["seq"], layer["rgb"], depth)
        win = (slice(r0, r1), slice(c0, c1))
        for name in ("n", "s", "s2", "n_half", "s_half"):
            whole = getattr(sums, name)
            part = getattr(band, name)
            whole.reshape(h, w, *whole.shape[1:])[win] += part.reshape(r1 - r0, c1 - c0,
                                                                       *part.shape[1:])
        if band.depth is not None:
            if sums.depth is None:
                sums.depth, sums.depth_n = np.zeros(w * h), np.zeros(w * h, np.int64)
            sums.depth.reshape(h, w)[win] += band.depth.reshape(r1 - r0, c1 - c0)
            sums.depth_n.reshape(h, w)[win] += band.depth_n.reshape(r1 - r0, c1 - c0)
    pa = PixelAdaptiveParams(type="pixel_adaptive")
    err = pixel_error(sums, pa)
    return err, funding_error(err, sums.n, max(b, 1), w, pa, FIRST_DILATION)


def replan(config: Config, plan: Plan, results: list[TaskResult], d: int) -> Plan:
    """The final plan: eq. 9 budgets from the base pass (see the module docstring)."""
    p: KdparParams = config.sampler
    w, h = config.image.width, config.image.height
    by_id = {r.id: r for r in results}
    prelude = sorted(plan.prelude, key=lambda t: t.id)
    layers = [base_samples(t, by_id[t.id], d, w, h) for t in prelude]
    b = int(prelude[0].data["base"]) if prelude else 1
    err, fund = first_pass(config, layers, b)
    count = np.bincount(np.concatenate([x["pix"] for x in layers]),
                        minlength=w * h).astype(np.float64)
    # a pixel of error e ends up with samples in proportion to about sqrt(e) (Neyman's
    # allocation, which pixel_adaptive's rounds approach as each pixel's error falls with
    # its samples): eq. 9's eps_i is what the subspace's pixels will ask for in the end
    need = np.sqrt(fund) ** (2.0 * p.budget_power) / np.maximum(count, 1)
    eps = np.array([need[x["pix"]].sum() for x in layers])
    vols = np.array([float(np.prod(np.asarray(t.data["hi"]) - np.asarray(t.data["lo"])))
                     for t in prelude])
    initial = np.array([len(x["pix"]) for x in layers], np.int64)
    final, raw, flat = subspace_budgets(eps, vols, initial, config.total_samples,
                                        int(plan.stats.get("prepare_capacity_used", 1)),
                                        p.budget_volume_share)
    grid_err = err.reshape(h, w)
    grid_fund = fund.reshape(h, w)
    tasks = []
    for i, (t, x) in enumerate(zip(prelude, layers, strict=True)):
        y0, y1, x0, x1 = pixel_window(np.asarray(t.data["lo"]), np.asarray(t.data["hi"]), w, h)
        # the prepare points and ids stay: the task makes its base points again from them
        data = {k: v for k, v in t.data.items()
                if k not in ("subspace", "rgb", "aux", "prepare_seq", "band_points")}
        data.update({
            "final": int(final[i]), "budget": int(final[i] - initial[i]),
            "base_rgb": x["rgb"], "base_aux": x["aux"], "base_seq": x["seq"],
            "funding": grid_fund[y0:y1, x0:x1].copy(),
            "halo": np.pad(grid_err, HALO)[y0:y1 + 2 * HALO, x0:x1 + 2 * HALO].copy(),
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
