"""Format-agnostic image IO with OpenImageIO, and the sRGB encoding (colour-science)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from kdpar.errors import UserError
from kdpar.io.atomic import atomic_path
from kdpar.io.paths import native


def _oiio_error(message: str, path: Path) -> str:
    """The first line of OpenImageIO's error text (it repeats itself over several lines),
    without the file name, which the UserError names anyway."""
    lines = [ln.strip() for ln in message.splitlines() if ln.strip()]
    return lines[0].replace(f" ({path})", "") if lines else "unknown error"


def read_image(path: str | Path) -> np.ndarray:
    """Read an RGB image that OpenImageIO reads as float ``(h, w, 3)``: the channels named
    R, G, B when there are (an EXR's AOVs are ignored), else the first three; one grey
    channel is replicated; alpha is dropped. PNG/JPEG are decoded from sRGB to linear.
    Anything else (two channels, only AOVs, a corrupt file) is a one-line UserError."""
    import OpenImageIO as oiio

    path = Path(path)
    if path.is_dir():
        raise UserError("is a folder, not an image", path)
    if not path.is_file():
        raise UserError("image file not found", path)
    buf = oiio.ImageBuf(native(path))
    if buf.has_error:
        raise UserError(f"cannot read image: {_oiio_error(buf.geterror(), path)}", path)
    spec = buf.spec()
    names = list(spec.channelnames)
    if all(c in names for c in "RGB"):
        take = [names.index(c) for c in "RGB"]
    elif spec.nchannels == 1:
        take = [0, 0, 0]
    elif spec.nchannels >= 3 and not any(c in names for c in "RGB"):
        take = [0, 1, 2]
    else:
        raise UserError(f"is not an RGB image: its {spec.nchannels} channel(s) are "
                        f"{', '.join(names)}", path)
    pixels = buf.get_pixels(oiio.FLOAT)
    if pixels is None or buf.has_error:
        raise UserError(f"cannot read image: {_oiio_error(buf.geterror(), path)}", path)
    pixels = np.asarray(pixels, dtype=np.float64).reshape(spec.height, spec.width,
                                                         spec.nchannels)
    rgb = pixels[..., take]
    if spec.get_string_attribute("oiio:ColorSpace", "").lower().startswith("srgb") or \
            spec.format.basetype in (oiio.UINT8, oiio.UINT16):
        rgb = srgb_decode(rgb)
    return rgb


_preload: threading.Thread | None = None


def preload() -> None:
    """Start importing OpenImageIO in a background thread, which the write stage would
    otherwise do after the render, serially. A render calls it as its tasks start, while
    this process mostly waits for its workers; a later import waits for the thread's (the
    module lock), so nothing else changes. (colour-science, 1-1.4 s, is not needed to
    write: :func:`srgb_encode`.)"""
    global _preload
    if _preload is None:
        def work() -> None:
            import OpenImageIO  # noqa: F401

        _preload = threading.Thread(target=work, name="kdpar-preload", daemon=True)
        _preload.start()


SRGB_LINEAR_MAX = 0.0031308   # IEC 61966-2-1: below it the encoding is linear
PNG_COMPRESSION_LEVEL = 1     # zlib's fastest (write_png)


def srgb_encode(linear: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB to sRGB-encoded values in [0, 1]: IEC 61966-2-1's encoding, the same
    operations as colour-science's ``eotf_inverse_sRGB`` (equal to the bit:
    tests/test_io_metrics.py), written out in place. Through colour-science it took 0.8 s
    of a 1.5 s write stage at 1 M pixels (eight whole-image temporaries, each one's pages
    touched for the first time), and the render had to import colour-science (1-1.4 s of
    CPU beside the workers)."""
    v = np.array(linear, dtype=np.float64)               # the one copy
    v *= 2.0 ** exposure
    v = np.asarray(np.nan_to_num(v, copy=False, nan=0.0, posinf=1.0))
    np.clip(v, 0.0, 1.0, out=v)
    curve = v > SRGB_LINEAR_MAX
    top = v[curve]
    v *= 12.92                                           # V = 12.92 L
    v[curve] = 1.055 * top ** (1 / 2.4) - 0.055          # V = 1.055 L^(1/2.4) - 0.055
    return np.clip(v, 0.0, 1.0, out=v)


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
    # zlib level 1 (OpenImageIO's default is 6): the same pixels, a 21 % larger preview,
    # written in 0.07 s instead of 0.25 s at 1024 x 1024 (billiards), in the write stage
    # every render waits for
    spec.attribute("png:compressionLevel", PNG_COMPRESSION_LEVEL)
    for k, v in (metadata or {}).items():
        spec.attribute(k, str(v))
    with atomic_path(path, ".png") as tmp:
        out = oiio.ImageOutput.create(native(tmp))
        if out is None or not out.open(native(tmp), spec):
            raise OSError(f"cannot write {path}: {oiio.geterror()}")
        ok = out.write_image(np.ascontiguousarray(enc))
        out.close()
        if not ok:
            raise OSError(f"cannot write {path}: {out.geterror()}")


def crop(image: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """The pixels ``[y0:y1, x0:x1]`` through OpenImageIO's ROI cut (bounds checked)."""
    import OpenImageIO as oiio

    h, w = image.shape[:2]
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ValueError(f"crop ({x0}, {y0})-({x1}, {y1}) is outside the {w}x{h} image")
    src = oiio.ImageBuf(np.ascontiguousarray(image, dtype=np.float32))
    out = oiio.ImageBufAlgo.cut(src, oiio.ROI(x0, x1, y0, y1))
    return np.asarray(out.get_pixels(oiio.FLOAT)).reshape(y1 - y0, x1 - x0, -1)[..., :3]


def mosaic(images: list[np.ndarray], columns: int | None = None, gap: int = 2,
           background: float = 1.0) -> np.ndarray:
    """Tile equally sized images in rows of ``columns`` with a ``gap``-pixel border,
    pasted with OpenImageIO."""
    import OpenImageIO as oiio

    if not images:
        raise ValueError("mosaic needs at least one image")
    h, w = images[0].shape[:2]
    if any(im.shape[:2] != (h, w) for im in images):
        raise ValueError("mosaic images must have the same size")
    cols = columns or len(images)
    rows = -(-len(images) // cols)
    W, H = cols * w + (cols + 1) * gap, rows * h + (rows + 1) * gap
    dst = oiio.ImageBuf(oiio.ImageSpec(W, H, 3, oiio.FLOAT))
    oiio.ImageBufAlgo.fill(dst, (background,) * 3)
    for i, im in enumerate(images):
        r, c = divmod(i, cols)
        src = oiio.ImageBuf(np.ascontiguousarray(im[..., :3], dtype=np.float32))
        oiio.ImageBufAlgo.paste(dst, gap + c * (w + gap), gap + r * (h + gap), 0, 0, src)
    return np.asarray(dst.get_pixels(oiio.FLOAT)).reshape(H, W, 3)
