"""`penumbra convert`: an EXR as an sRGB PNG at an exposure, as an EXR, or its numbers."""
import numpy as np
import pytest
from PIL import Image

from clitools import assert_user_error
from scenes.files import read_exr, write_exr


@pytest.fixture
def exr(tmp_path):
    """A 6 × 4 linear image with known values: a ramp, one NaN, one +Inf, one negative."""
    rng = np.random.default_rng(5)
    img = rng.uniform(0.0, 0.4, (4, 6, 3)).astype(np.float32)
    img[0, 0] = [np.nan, 0.1, 0.1]
    img[1, 1] = [np.inf, 0.2, 0.2]
    img[2, 2] = [-0.5, 0.3, 0.3]
    path = tmp_path / "in.exr"
    write_exr(path, img)
    return path, img


def _srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def test_png_at_an_exposure_is_the_srgb_of_the_scaled_radiance(penumbra, exr, tmp_path):
    path, img = exr
    out = tmp_path / "view" / "out.png"
    r = penumbra("convert", path, out, "--exposure", 1)
    assert r.rc == 0 and r.err == "" and "exposure +1 stops" in r.out and "1 nan, 1 inf, 1 negative" in r.out
    png = np.asarray(Image.open(out).convert("RGB")).astype(int)
    ok = np.isfinite(img).all(axis=-1)
    want = np.rint(_srgb(img.astype(np.float64) * 2.0) * 255)
    assert np.abs(png[ok] - want[ok]).max() <= 1
    assert (png[1, 1, 0] == 255) and (png[0, 0, 0] == 0)  # +Inf white, NaN black (render's tone mapping)


def test_exr_out_keeps_the_values(penumbra, exr, tmp_path):
    path, img = exr
    r = penumbra("convert", path, tmp_path / "copy.exr")
    assert r.rc == 0
    assert np.array_equal(read_exr(tmp_path / "copy.exr"), img, equal_nan=True)


def test_json_gives_the_numbers_without_writing(penumbra, exr, tmp_path):
    path, img = exr
    r = penumbra("convert", path, "--json")
    assert r.rc == 0 and r.err == ""
    body = r.json()
    assert body["output"] is None and (body["width"], body["height"]) == (6, 4)
    assert (body["nan"], body["inf"], body["negative"]) == (1, 1, 1)
    g = img[..., 1].astype(np.float64)
    assert body["channels"]["G"]["mean"] == pytest.approx(g.mean())
    assert body["channels"]["G"]["max"] == pytest.approx(g.max())
    r_ = img[..., 0].astype(np.float64)
    assert body["channels"]["R"]["min"] == pytest.approx(-0.5)
    assert body["channels"]["R"]["max"] == pytest.approx(r_[np.isfinite(r_)].max())
    lum = img.astype(np.float64) @ [0.2126, 0.7152, 0.0722]
    assert body["luminance"]["median"] == pytest.approx(np.median(lum[np.isfinite(lum)]))
    assert list(tmp_path.iterdir()) == [path]


def test_convert_mistakes_are_one_line(penumbra, exr, tmp_path):
    path, _ = exr
    assert_user_error(penumbra("convert", tmp_path / "nope.exr", tmp_path / "a.png"), "no such EXR file")
    assert_user_error(penumbra("convert", path), "give OUT")
    assert_user_error(penumbra("convert", path, tmp_path / "a.jpg"), "a.jpg", ".png or .exr")
    assert_user_error(penumbra("convert", path, path), "is the input")
    assert_user_error(penumbra("convert", path, tmp_path / "a.png", "--exposure", 100), "--exposure")
    png = tmp_path / "p.png"
    png.write_bytes(b"\x89PNG")
    assert_user_error(penumbra("convert", png, tmp_path / "b.png"), "reads an .exr")
    assert_user_error(penumbra("convert", tmp_path / "nope.exr", "--json"), "no such EXR file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.exr", "p.png"]
