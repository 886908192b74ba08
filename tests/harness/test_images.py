"""harness.images: what `penumbra render --out` adds to the shared writers — the exposure,
the sRGB tag and the choice of format by suffix (the sRGB encoding and the PNG writer are
reports.images', the EXR writer and the atomic write scenes.files': tests/reports,
tests/scenes/test_files.py)."""
import os
import stat

import numpy as np
import pytest

from clitools import listing, read_exr, read_png
from harness import images
from reports.images import srgb_encode


def _srgb_reference(x):
    """IEC 61966-2-1 in float64, one value at a time."""
    x = min(max(float(x), 0.0), 1.0)
    s = 12.92 * x if x <= 0.0031308 else 1.055 * x ** (1 / 2.4) - 0.055
    return int(np.floor(s * 255.0 + 0.5))


def test_exposed_matches_reference_formula():
    rng = np.random.default_rng(7)
    lin = np.concatenate([rng.random(3000), rng.random(300) * 0.004, [0.0, 0.0031308, 1.0, 0.5]])
    lin = lin[: (len(lin) // 3) * 3].reshape(1, -1, 3).astype(np.float32)
    got = images.exposed(lin)
    assert got.dtype == np.uint8 and got.shape == lin.shape
    want = np.vectorize(_srgb_reference)(lin.astype(np.float64))
    assert np.abs(got.astype(int) - want).max() <= 1  # round half to even vs half up
    assert (got == want).mean() > 0.99


def test_exposed_known_values_and_clipping():
    """+Inf after the exposure is white, −Inf and NaN black (reports.images.srgb_encode)."""
    lin = np.array([[[0.0, 1.0, 0.5], [-1.0, 7.0, np.nan], [np.inf, -np.inf, 0.2158605]]], np.float32)  # sRGB 128/255
    got = images.exposed(lin)
    np.testing.assert_array_equal(got, [[[0, 255, 188], [0, 255, 0], [255, 0, 128]]])
    np.testing.assert_array_equal(images.exposed(lin, 3.0), srgb_encode(lin * 8.0))


def test_exposed_is_monotonic():
    lin = np.linspace(0.0, 1.0, 4096, dtype=np.float32).reshape(1, -1, 1).repeat(3, axis=2)
    s = images.exposed(lin)[0, :, 0].astype(int)
    assert (np.diff(s) >= 0).all() and s[0] == 0 and s[-1] == 255
    assert len(np.unique(s)) == 256


def test_exposure_is_in_stops():
    lin = np.full((1, 1, 3), 0.1, np.float32)
    np.testing.assert_array_equal(images.exposed(lin, 1.0), images.exposed(lin * 2))
    np.testing.assert_array_equal(images.exposed(lin, -2.0), images.exposed(lin / 4))


def test_write_png_pixels(tmp_path):
    rng = np.random.default_rng(13)
    lin = rng.random((6, 9, 3)).astype(np.float32)
    images.write_png(tmp_path / "a.png", lin, exposure=0.5)
    fmt, mode, size, info, px = read_png(tmp_path / "a.png")
    assert (fmt, mode, size) == ("PNG", "RGB", (9, 6))
    assert info.get("srgb") == 0  # sRGB chunk, perceptual intent
    np.testing.assert_array_equal(px, images.exposed(lin, 0.5))


def test_write_image_dispatch_and_bad_suffix(tmp_path):
    lin = np.zeros((2, 2, 3), np.float32)
    images.write_image(tmp_path / "a.EXR", lin)
    assert read_exr(tmp_path / "a.EXR").shape == (2, 2, 3)
    images.write_image(tmp_path / "new" / "b.png", lin)  # the folder is made
    assert read_png(tmp_path / "new" / "b.png")[0] == "PNG"
    with pytest.raises(ValueError, match="png or .exr"):
        images.write_image(tmp_path / "a.jpg", lin)
    assert listing(tmp_path) == ["a.EXR", "new", "new/b.png"]


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002], ids=oct)
def test_written_files_follow_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        images.write_image(tmp_path / "a.png", np.zeros((2, 2, 3), np.float32))
        images.write_image(tmp_path / "a.exr", np.zeros((2, 2, 3), np.float32))
    finally:
        os.umask(old)
    for name in ("a.png", "a.exr"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask
