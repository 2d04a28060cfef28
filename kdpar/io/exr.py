"""Linear EXR output with the OpenEXR bindings: float32 RGB, AOVs and metadata."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import OpenEXR

from kdpar.io.atomic import atomic_path
from kdpar.io.paths import native


def write_exr(path: str | Path, rgb: np.ndarray, aovs: Mapping[str, np.ndarray] | None = None,
              metadata: Mapping[str, str] | None = None, half: bool = False) -> None:
    """Write ``rgb`` ``(h, w, 3)`` (and single-channel ``aovs`` ``(h, w)``) to ``path``.

    Channels are float32 (``half=True``: float16, for compact references); ``metadata``
    entries become string attributes of the header. The file is written atomically.
    """
    dtype = np.float16 if half else np.float32
    channels = {"RGB": np.ascontiguousarray(rgb, dtype=dtype)}
    for name, value in (aovs or {}).items():
        channels[name] = np.ascontiguousarray(value, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    if OpenEXR.global_thread_count() == 0:
        # OpenEXR's own pool compresses the scanline blocks on every core (the same bytes:
        # each block is compressed alone); 1 M pixels, RGB and 4 AOVs: 0.22-0.25 s
        # against 0.40-0.60 s on one thread
        OpenEXR.set_global_thread_count(os.cpu_count() or 1)
    for key, value in (metadata or {}).items():
        header[key] = str(value)
    with atomic_path(path, ".exr") as tmp:
        with OpenEXR.File(header, channels) as f:
            f.write(native(tmp))


def read_exr(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, object]]:
    """Read an EXR written by :func:`write_exr`: RGB, the other channels, the header."""
    with OpenEXR.File(native(path), separate_channels=True) as f:
        header = dict(f.header())
        chans = {name: np.array(ch.pixels) for name, ch in f.channels().items()}
    rgb = np.stack([chans.pop(c) for c in ("R", "G", "B")], axis=-1)
    return rgb, chans, header
