"""`penumbra render`: the image files (sRGB PNG of the requested size, linear EXR equal
to the frame's colour) and the `--json` result {out, time_s, passes}."""
import os
import stat

import numpy as np
import pytest

import rasterizer
import scenes
from clitools import H, W, listing, read_exr, read_png
from harness.images import exposed

STATUSES = {"ran", "reused", "skipped"}


def _frame(name, width=W, height=H, **kw):
    return rasterizer.render(scenes.load(name, width, height), **kw)


def test_render_json_result(penumbra, tmp_path):
    out = tmp_path / "box.png"
    r = penumbra("render", "box_on_plane", "--width", W, "--height", H, "--out", out, "--json")
    assert r.rc == 0 and r.err == ""
    result = r.json()  # stdout is nothing but the JSON document
    assert set(result) == {"out", "time_s", "passes"}
    assert result["out"] == str(out)
    assert out.is_file()

    t = result["time_s"]
    assert "total" in t
    assert all(isinstance(v, float) and v >= 0.0 and np.isfinite(v) for v in t.values()), t
    parts = {k: v for k, v in t.items() if k != "total"}
    assert parts, "time_s has the passes' times as well as the total"
    assert t["total"] == pytest.approx(sum(parts.values()), rel=1e-9, abs=1e-12)
    assert t["total"] > 0.0

    passes = result["passes"]
    assert isinstance(passes, list) and passes
    for p in passes:
        assert set(p) == {"name", "status", "reason"}, p
        assert isinstance(p["name"], str) and p["name"]
        assert p["status"] in STATUSES
        assert isinstance(p["reason"], str)
        if p["status"] != "ran":
            assert p["reason"].strip(), f"a {p['status']} pass says why: {p}"
    # every pass that ran has a time; the forward baseline says it skips shadows
    for p in passes:
        if p["status"] == "ran":
            assert p["name"] in t
    by_name = {p["name"]: p for p in passes}
    assert by_name["shadow"]["status"] == "skipped"


def test_render_text_output(penumbra, tmp_path):
    out = tmp_path / "box.png"
    r = penumbra("render", "box_on_plane", "--width", W, "--height", H, "--out", out)
    assert r.rc == 0 and r.err == ""
    assert len(r.out.splitlines()) == 1
    assert str(out) in r.out and f"{W}×{H}" in r.out and "forward" in r.out


def test_png_is_srgb_png_of_requested_size(penumbra, tmp_path):
    out = tmp_path / "a.png"
    r = penumbra("render", "two_mirrors", "--width", 40, "--height", 20, "--out", out)
    assert r.rc == 0, r.err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fmt, mode, size, info, px = read_png(out)
    assert (fmt, mode, size) == ("PNG", "RGB", (40, 20))  # Pillow's size is (W, H)
    assert px.shape == (20, 40, 3) and px.dtype == np.uint8
    assert "srgb" in info, "the PNG declares its colour space (sRGB chunk)"
    assert px.max() > px.min(), "not a blank image"


@pytest.mark.parametrize("scene", ["box_on_plane", "env_mirrors", "area_light"])
def test_exr_equals_frame_colour_exactly(penumbra, tmp_path, scene):
    out = tmp_path / "a.exr"
    r = penumbra("render", scene, "--width", W, "--height", H, "--out", out)
    assert r.rc == 0, r.err
    pixels = read_exr(out)
    assert pixels.dtype == np.float32 and pixels.shape == (H, W, 3)
    color = _frame(scene).color
    np.testing.assert_array_equal(pixels, color)
    assert pixels.max() > 0.0


def test_exr_is_linear_not_clipped_or_encoded(penumbra, tmp_path):
    """The EXR keeps linear radiance: values above 1 survive (area_light shows its bright panel), and
    the PNG written beside it is exactly its sRGB encoding."""
    exr, png = tmp_path / "a.exr", tmp_path / "a.png"
    for out in (exr, png):
        assert penumbra("render", "area_light", "--width", 40, "--height", 30, "--out", out).rc == 0
    linear = read_exr(exr)
    assert linear.max() > 1.0
    *_, px = read_png(png)
    np.testing.assert_array_equal(px, exposed(linear))


@pytest.mark.parametrize("shading", ["flat", "gouraud", "phong"])
def test_png_equals_srgb_of_exr(penumbra, tmp_path, shading):
    exr, png = tmp_path / "a.exr", tmp_path / "a.png"
    for out in (exr, png):
        r = penumbra("render", "torus_self_shadow", "--shading", shading, "--width", W, "--height", H, "--out", out)
        assert r.rc == 0, r.err
    linear = read_exr(exr)
    np.testing.assert_array_equal(linear, _frame("torus_self_shadow", shading=shading).color)
    *_, px = read_png(png)
    np.testing.assert_array_equal(px, exposed(linear))


def test_shading_modes_differ(penumbra, tmp_path):
    """--shading reaches the renderer: flat and phong give different images."""
    images = {}
    for shading in ("flat", "phong"):
        out = tmp_path / f"{shading}.exr"
        assert penumbra("render", "torus_self_shadow", "--shading", shading, "--width", W, "--height", H,
                        "--out", out).rc == 0
        images[shading] = read_exr(out)
    assert not np.array_equal(images["flat"], images["phong"])


def test_exposure_scales_png_only(penumbra, tmp_path):
    exr, png = tmp_path / "a.exr", tmp_path / "a.png"
    assert penumbra("render", "box_on_plane", "--width", W, "--height", H, "--exposure", 1.5, "--out", exr).rc == 0
    assert penumbra("render", "box_on_plane", "--width", W, "--height", H, "--exposure", 1.5, "--out", png).rc == 0
    linear = read_exr(exr)
    np.testing.assert_array_equal(linear, _frame("box_on_plane").color)  # EXR ignores exposure
    *_, px = read_png(png)
    np.testing.assert_array_equal(px, exposed(linear, 1.5))
    assert not np.array_equal(px, exposed(linear))


def test_param_reaches_technique(penumbra, tmp_path):
    """--param area_samples changes the area-light estimate and matches the in-process
    render with the same (coerced) parameter."""
    outs = {}
    for n in (1, 64):
        out = tmp_path / f"s{n}.exr"
        r = penumbra("render", "area_light", "--param", f"area_samples={n}", "--width", W, "--height", H,
                     "--out", out)
        assert r.rc == 0, r.err
        outs[n] = read_exr(out)
        np.testing.assert_array_equal(outs[n], _frame("area_light", params={"area_samples": n}).color)
    assert not np.array_equal(outs[1], outs[64])


def test_requested_sizes(penumbra, tmp_path):
    """Random sizes (seeded), plus the 1 × 1 edge case: the PNG has exactly that size."""
    rng = np.random.default_rng(20240611)
    sizes = [(1, 1), (1, 7), (9, 1)] + [tuple(int(x) for x in rng.integers(2, 49, size=2)) for _ in range(3)]
    for w, h in sizes:
        out = tmp_path / f"{w}x{h}.png"
        r = penumbra("render", "stairs", "--width", w, "--height", h, "--out", out)
        assert r.rc == 0, r.err
        *_, size, _, px = read_png(out)
        assert size == (w, h) and px.shape == (h, w, 3)


def test_width_alone_keeps_scene_height(penumbra, tmp_path):
    out = tmp_path / "a.png"
    assert penumbra("render", "box_on_plane", "--width", 20, "--out", out).rc == 0
    *_, size, _, _ = read_png(out)
    assert size == (20, scenes.load("box_on_plane").camera.height)


def test_overwrites_existing_output_atomically(penumbra, tmp_path):
    out = tmp_path / "a.png"
    out.write_bytes(b"old contents")
    assert penumbra("render", "box_on_plane", "--width", W, "--height", H, "--out", out).rc == 0
    fmt, *_ = read_png(out)
    assert fmt == "PNG"
    assert listing(tmp_path) == ["a.png"], "no temporary files are left behind"


def test_creates_missing_output_folder(penumbra, tmp_path):
    out = tmp_path / "out" / "sub" / "a.exr"
    assert penumbra("render", "box_on_plane", "--width", W, "--height", H, "--out", out).rc == 0
    assert read_exr(out).shape == (H, W, 3)
    assert listing(tmp_path / "out") == ["sub", "sub/a.exr"]


@pytest.mark.parametrize("suffix", [".png", ".exr", ".PNG"])
def test_output_file_mode_follows_umask(penumbra, tmp_path, suffix):
    """Outputs get an ordinary file's permissions (0o666 & ~umask), not mkstemp's 0o600."""
    old = os.umask(0o022)
    try:
        out = tmp_path / f"a{suffix}"
        assert penumbra("render", "box_on_plane", "--width", 8, "--height", 8, "--out", out).rc == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o644
