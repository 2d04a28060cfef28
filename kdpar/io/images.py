"""Format-agnostic image IO with OpenImageIO, and the sRGB encoding (colour-science)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kdpar.errors import UserError
from kdpar.io.atomic import atomic_path


def read_image(path: str | Path) -> np.ndarray:
    """Read any image OpenImageIO reads as float RGB ``(h, w, 3)`` (alpha dropped; grey
    replicated). PNG/JPEG are decoded from sRGB to linear."""
    import OpenImageIO as oiio

    path = Path(path)
    if not path.is_file():
        raise UserError("image file not found", path)
    buf = oiio.ImageBuf(str(path))
    if buf.has_error:
        raise UserError(f"cannot read image: {buf.geterror()}", path)
    spec = buf.spec()
    pixels = buf.get_pixels(oiio.FLOAT)
    if pixels is None or buf.has_error:
        raise UserError(f"cannot read image: {buf.geterror()}", path)
    pixels = np.asarray(pixels, dtype=np.float64).reshape(spec.height, spec.width,
                                                         spec.nchannels)
    if spec.nchannels == 1:
        pixels = np.repeat(pixels, 3, axis=-1)
    rgb = pixels[..., :3]
    if spec.get_string_attribute("oiio:ColorSpace", "").lower().startswith("srgb") or \
            spec.format.basetype in (oiio.UINT8, oiio.UINT16):
        rgb = srgb_decode(rgb)
    return rgb


def srgb_encode(linear: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB to sRGB-encoded values in [0, 1] (IEC 61966-2-1 via colour-science)."""
    import colour

    scaled = np.clip(np.nan_to_num(linear * 2.0 ** exposure, nan=0.0, posinf=1.0), 0.0, 1.0)
    return np.clip(colour.models.eotf_inverse_sRGB(scaled), 0.0, 1.0)


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """sRGB-encoded values to linear RGB."""
    import colour

    return colour.models.eotf_sRGB(np.clip(encoded, 0.0, 1.0))


def write_png(path: str | Path, linear: np.ndarray, exposure: float = 0.0,
              metadata: dict[str, str] | None = None) -> None:
    """Write the 8-bit sRGB encoding of ``linear`` RGB to ``path`` atomically."""
    import OpenImageIO as oiio

    enc = np.round(srgb_encode(linear, exposure) * 255.0).astype(np.uint8)
    h, w = enc.shape[:2]
    spec = oiio.ImageSpec(w, h, 3, oiio.UINT8)
    spec.attribute("oiio:ColorSpace", "sRGB")
    for k, v in (metadata or {}).items():
        spec.attribute(k, str(v))
    with atomic_path(path, ".png") as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise OSError(f"cannot write {path}: {oiio.geterror()}")
        ok = out.write_image(np.ascontiguousarray(enc))
        out.close()
        if not ok:
            raise OSError(f"cannot write {path}: {out.geterror()}")
