"""The memory figure of ``kdpar info``: a measured process baseline plus estimated data.

A render's peak RSS is mostly fixed cost: the interpreter, numpy/scipy/numba, the oracle
(its scene, meshes, BVH) and, in the main process, the image libraries of the write stage
(OpenImageIO, OpenEXR). That part is **measured** here, in this process:
the RSS after building the oracle and evaluating one sample (what a pool worker holds
before its first task), then after loading the image libraries (the main process). The
part that grows with the image is **estimated** from the config: the film's accumulation
buffers and final image, plus the sampler's own arrays (its ``memory_estimate``, e.g. the
kdpar sampler's largest subspace; otherwise one batch of points, values and temporaries).

    total = main process + local workers x worker process + data

Not covered: jitted sampler kernels loaded at render time (tens of MiB), a Dask
scheduler and its nannies, and remote workers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kdpar import registry
from kdpar.config import Config
from kdpar.errors import UserError
from kdpar.memory import current_rss_mb
from kdpar.oracle import Oracle

COVERS = ("measured process baselines (oracle built, one sample evaluated; the main process "
          "with the image libraries) + estimated film and sampler data; not the jitted "
          "sampler kernels, a Dask scheduler or remote workers")


@dataclass(frozen=True)
class MemoryEstimate:
    data_mb: float
    main_process_mb: float
    worker_process_mb: float
    workers: int

    @property
    def total_mb(self) -> float:
        return self.main_process_mb + self.workers * self.worker_process_mb + self.data_mb

    def to_json(self) -> dict[str, float | int | str]:
        return {"total_mb": self.total_mb, "data_mb": self.data_mb,
                "main_process_mb": self.main_process_mb,
                "worker_process_mb": self.worker_process_mb, "workers": self.workers,
                "covers": COVERS}


def estimate_memory_bytes(config: Config, d: int) -> int:
    """Bytes of render data at the peak, roughly: film buffers plus the sampler's needs
    (not the interpreter, libraries or oracle: see :func:`estimate_memory`)."""
    pixels = config.image.width * config.image.height
    film = pixels * (3 + 4) * 8 * 2          # accumulation buffers and the final image
    sampler = registry.get("sampler", config.sampler.type)
    per_sampler = getattr(sampler.params, "memory_estimate", None)
    if per_sampler is not None:
        return film + int(per_sampler(config, d))
    batch = getattr(config.sampler, "batch_size", 65536)
    return film + batch * (d + 3 + 4) * 8 * 4   # a batch of points, values, temporaries


def machine_memory_bytes() -> int:
    """This machine's physical memory (only ever used to refuse a render that cannot fit;
    it never changes an image)."""
    import psutil

    return int(psutil.virtual_memory().total)


def fits(config: Config, d: int) -> str | None:
    """``None`` when the render's data can fit in this machine's memory, else why not."""
    need = estimate_memory_bytes(config, d)
    have = machine_memory_bytes()
    if need <= have:
        return None
    return (f"the render needs about {need / 2**30:.3g} GiB for its film and sampler data "
            f"(estimated from {config.image.width}x{config.image.height} pixels at "
            f"{config.samples.spp} spp, N_T = {config.total_samples}), more than this "
            f"machine's {have / 2**30:.3g} GiB; reduce image.width/height or samples.spp")


def check_fits(config: Config, d: int) -> None:
    """Refuse up front (a UserError naming the config) a render that cannot fit."""
    why = fits(config, d)
    if why is not None:
        raise UserError(why, config.source, "image")


def local_workers(config: Config, tasks: int | None = None) -> int:
    """Worker processes the executor starts on this machine: an executor block with a
    ``workers`` parameter starts that many (at most one per task), unless it names a
    remote ``address``; the serial executor runs tasks in the main process."""
    n = int(getattr(config.executor, "workers", 0) or 0)
    if getattr(config.executor, "address", None):
        return 0
    return min(n, tasks) if tasks is not None else n


def estimate_memory(config: Config, oracle: Oracle, tasks: int | None = None
                    ) -> MemoryEstimate:
    """Measure this process's baselines with ``oracle`` (built by the caller) and add the
    estimated data of ``config`` (see the module docstring)."""
    oracle.evaluate(np.full((1, len(oracle.dimensions)), 0.5))
    worker = current_rss_mb()
    import OpenEXR  # noqa: F401  (the write stage's libraries, measured with the main process)
    import OpenImageIO  # noqa: F401

    main = max(current_rss_mb(), worker)
    data = estimate_memory_bytes(config, len(oracle.dimensions)) / 2**20
    return MemoryEstimate(data, main, worker, local_workers(config, tasks))
