"""EXR/PNG round trips with metadata; metric values on known image pairs; `kdpar compare`."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kdpar import metrics
from kdpar.io.exr import read_exr, write_exr
from kdpar.io.images import read_image, srgb_decode, srgb_encode, write_png
from tests.cli_util import run_cli


def test_exr_round_trip_with_aovs_and_metadata(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.random((5, 7, 3)) * 10
    aovs = {"spp": np.full((5, 7), 4.0), "Z": rng.random((5, 7))}
    write_exr(tmp_path / "a.exr", rgb, aovs, {"kdpar:config_hash": "abc123"})
    back, chans, header = read_exr(tmp_path / "a.exr")
    np.testing.assert_array_equal(back, rgb.astype(np.float32))
    np.testing.assert_array_equal(chans["spp"], 4.0)
    np.testing.assert_array_equal(chans["Z"], aovs["Z"].astype(np.float32))
    assert header["kdpar:config_hash"] == "abc123"
    # OpenImageIO reads the same pixels
    np.testing.assert_allclose(read_image(tmp_path / "a.exr"), rgb.astype(np.float32))


def test_half_exr(tmp_path):
    rgb = np.linspace(0, 2, 3 * 4 * 3).reshape(3, 4, 3)
    write_exr(tmp_path / "h.exr", rgb, half=True)
    back, _, _ = read_exr(tmp_path / "h.exr")
    assert back.dtype == np.float16
    np.testing.assert_allclose(back, rgb, rtol=1e-3)


def test_png_is_srgb_encoded_and_exposed(tmp_path):
    lin = np.array([[[0.0, 0.0031308, 0.5], [0.18, 1.0, 4.0]]])
    write_png(tmp_path / "a.png", lin)
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(tmp_path / "a.png"))
    px = buf.get_pixels(oiio.UINT8).reshape(1, 2, 3)
    # IEC 61966-2-1: 0.5 -> 0.7354, 0.18 -> 0.4614, clipped above 1
    assert px.tolist() == [[[0, 10, 188], [118, 255, 255]]]
    write_png(tmp_path / "b.png", lin, exposure=-2.0)  # 4.0 * 2^-2 = 1.0
    px = oiio.ImageBuf(str(tmp_path / "b.png")).get_pixels(oiio.UINT8).reshape(1, 2, 3)
    assert px[0, 1, 2] == 255 and px[0, 0, 2] == round(srgb_encode(np.array(0.125)) * 255)
    np.testing.assert_allclose(srgb_decode(srgb_encode(np.array([0.01, 0.5]))), [0.01, 0.5])


def test_metrics_on_known_pairs():
    ref = np.full((4, 4, 3), 0.5)
    img = ref + 0.1
    assert metrics.mse(img, ref) == pytest.approx(0.01)
    assert metrics.relmse(img, ref) == pytest.approx(0.01 / (0.25 + 0.01))
    assert metrics.psnr(img, ref) == pytest.approx(20.0)
    assert metrics.psnr(ref, ref) == math.inf
    assert metrics.flip(ref, ref) == 0.0
    noisy = np.clip(ref + np.random.default_rng(1).normal(0, 0.2, ref.shape), 0, 1)
    big = np.tile(noisy, (8, 8, 1))
    assert 0.0 < metrics.flip(np.tile(img, (8, 8, 1)), np.tile(ref, (8, 8, 1))) \
        < metrics.flip(big, np.tile(ref, (8, 8, 1)))
    with pytest.raises(ValueError, match="shape"):
        metrics.mse(img[:2], ref)


def test_compare_cli_json(tmp_path):
    ref = np.full((6, 6, 3), 0.25)
    write_exr(tmp_path / "ref.exr", ref)
    write_exr(tmp_path / "img.exr", ref + 0.05)
    code, out, err = run_cli("compare", str(tmp_path / "img.exr"), str(tmp_path / "ref.exr"),
                             "--json")
    assert code == 0, err
    m = json.loads(out)
    assert list(m) == ["mse", "relmse", "psnr", "flip"]
    assert m["mse"] == pytest.approx(0.0025, rel=1e-6)
    assert m["relmse"] == pytest.approx(0.0025 / (0.0625 + 0.01), rel=1e-5)
    assert m["psnr"] == pytest.approx(10 * math.log10(1 / 0.0025), rel=1e-6)
    assert m["flip"] > 0
    write_exr(tmp_path / "small.exr", ref[:3])
    code, _, err = run_cli("compare", str(tmp_path / "small.exr"), str(tmp_path / "ref.exr"))
    assert code == 2 and err.strip() == (f"{tmp_path / 'small.exr'}: is 6x3, the reference "
                                         f"{tmp_path / 'ref.exr'} is 6x6")
    code, _, err = run_cli("compare", str(tmp_path / "none.exr"), str(tmp_path / "ref.exr"))
    assert code == 2 and "image file not found" in err


def test_compare_cli_identical_nan_channels_and_corrupt_files(tmp_path):
    ref = np.full((4, 5, 3), 0.25)
    write_exr(tmp_path / "ref.exr", ref)
    # identical: PSNR is infinite, and says so in both forms
    code, out, _ = run_cli("compare", str(tmp_path / "ref.exr"), str(tmp_path / "ref.exr"),
                           "--json")
    assert code == 0 and json.loads(out)["psnr"] == "inf" and float(json.loads(out)["psnr"])
    code, out, _ = run_cli("compare", str(tmp_path / "ref.exr"), str(tmp_path / "ref.exr"))
    assert code == 0 and "psnr    inf  (identical images)" in out
    # an image holding NaN is not a perfect match: exit 2, one line, nothing on stdout
    nan = ref.copy()
    nan[1, 2, 0] = np.nan
    write_exr(tmp_path / "nan.exr", nan)
    for extra in ((), ("--json",)):
        code, out, err = run_cli("compare", str(tmp_path / "nan.exr"), str(tmp_path / "ref.exr"),
                                 *extra)
        assert code == 2 and out == ""
        assert err.strip() == (f"{tmp_path / 'nan.exr'}: 1 pixel value(s) are NaN or "
                               "infinite: the metrics are undefined")
    # channels that are not RGB are named, not reported as a size mismatch
    write_exr(tmp_path / "aov.exr", ref, {"Z": np.ones((4, 5))})
    code, _, _ = run_cli("compare", str(tmp_path / "aov.exr"), str(tmp_path / "ref.exr"))
    assert code == 0  # RGB is taken by name, the AOV ignored
    import OpenEXR

    two = {"U": np.zeros((4, 5), np.float32), "V": np.zeros((4, 5), np.float32)}
    with OpenEXR.File({"type": OpenEXR.scanlineimage}, two) as f:
        f.write(str(tmp_path / "two.exr"))
    only = {"Z": np.zeros((4, 5), np.float32), "spp": np.zeros((4, 5), np.float32)}
    with OpenEXR.File({"type": OpenEXR.scanlineimage}, only) as f:
        f.write(str(tmp_path / "zspp.exr"))
    for name in ("two.exr", "zspp.exr"):
        code, _, err = run_cli("compare", str(tmp_path / name), str(tmp_path / "ref.exr"))
        assert code == 2 and "is not an RGB image: its 2 channel(s) are" in err, err
    # a corrupt file: one line, said once
    (tmp_path / "bad.exr").write_bytes((tmp_path / "ref.exr").read_bytes()[:200])
    code, _, err = run_cli("compare", str(tmp_path / "bad.exr"), str(tmp_path / "ref.exr"))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert err.count("EXR_ERR") <= 1 and "cannot read image" in err


def test_outputs_readable_by_oiiotool(tmp_path):
    # the OpenImageIO wheel installs oiiotool beside the interpreter
    oiiotool = shutil.which("oiiotool", path=str(Path(sys.executable).parent))
    assert oiiotool is not None
    write_exr(tmp_path / "a.exr", np.ones((3, 2, 3)), {"spp": np.ones((3, 2))})
    write_png(tmp_path / "a.png", np.ones((3, 2, 3)))
    for name in ("a.exr", "a.png"):
        out = subprocess.run([oiiotool, "--info", "-v", str(tmp_path / name)],
                             capture_output=True, text=True, check=True).stdout
        assert re.search(r":\s+2 x\s+3, (4|3) channel", out), out
    assert "channel list: R, G, B, spp" in subprocess.run(
        [oiiotool, "--info", "-v", str(tmp_path / "a.exr")], capture_output=True, text=True,
        check=True).stdout


def test_crop_and_mosaic():
    from kdpar.io.images import crop, mosaic

    a = np.arange(4 * 5 * 3, dtype=np.float64).reshape(4, 5, 3)
    np.testing.assert_array_equal(crop(a, 1, 2, 4, 4), a[2:4, 1:4])
    with pytest.raises(ValueError, match="outside"):
        crop(a, 0, 0, 6, 1)
    b = np.zeros((4, 5, 3))
    m = mosaic([a, b], gap=1, background=0.5)
    assert m.shape == (6, 13, 3)
    np.testing.assert_array_equal(m[1:5, 1:6], a)
    np.testing.assert_array_equal(m[1:5, 7:12], b)
    assert np.all(m[0] == 0.5) and np.all(m[:, 6] == 0.5)


def test_srgb_encode_is_colour_sciences_encoding_to_the_bit():
    import colour

    rng = np.random.default_rng(3)
    linear = np.concatenate([
        rng.random(200_000), rng.random(20_000) * 0.01, np.geomspace(1e-12, 1.0, 5_000),
        [0.0, 0.0031308, np.nextafter(0.0031308, 1.0), np.nextafter(0.0031308, 0.0), 1.0,
         1.5, -0.2, np.nan, np.inf, -np.inf, 0.25, 0.75]]).reshape(-1, 4, 3)
    for exposure in (0.0, 1.5, -2.0):
        scaled = np.clip(np.nan_to_num(linear * 2.0 ** exposure, nan=0.0, posinf=1.0),
                         0.0, 1.0)
        want = np.clip(colour.models.eotf_inverse_sRGB(scaled), 0.0, 1.0)
        got = srgb_encode(linear, exposure)
        np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
    assert float(srgb_encode(np.array(0.18))) == float(colour.models.eotf_inverse_sRGB(0.18))
