"""The llvmpipe peer (harness/peer.py) draws the same work as penumbra, and `bench --peer`.

The peer's forward image matches penumbra's forward render pixel for pixel (to float32
precision, a handful of cone-edge pixels aside), its depth-only and shaded raster frames
cover exactly the pixels penumbra's `draw` covers, its shaded frame is penumbra's Lambert
shading, and the CLI prints penumbra / llvmpipe ratios — or, without a peer, one line
saying how to get it and exit code 2.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import sys

import numpy as np
import pytest

from clitools import assert_user_error
from harness import bench, peer
from harness.bench import case_geometry
from rasterizer import render
from rasterizer.framebuffer import Framebuffer
from rasterizer.interpolate import Fragments
from rasterizer.pipeline import draw
from rasterizer.shading import build_emitters, direct_radiance
from rasterizer.state import DEPTH_ONLY, Cull, PipelineState
from scenes import load
from scenes.model import DirectionalLight

HAVE_PEER, WHY = peer.available()
needs_peer = pytest.mark.skipif(not HAVE_PEER, reason=WHY)


def _relative_error(ours: np.ndarray, theirs: np.ndarray) -> np.ndarray:
    """(H, W) mean over RGB of |ours − theirs| / max(|theirs|, 1e-3 · max theirs): relative,
    except where a pixel is ~0 (at a spot cone's edge float32 and float64 part there)."""
    a, b = np.asarray(ours, np.float64), np.asarray(theirs, np.float64)
    return (np.abs(a - b) / np.maximum(np.abs(b), 1e-3 * np.abs(b).max())).mean(axis=-1)


def assert_same_image(peer_img: np.ndarray, ours: np.ndarray, min_covered: float = 0.2) -> None:
    """Covered pixels (non-zero in either image) agree: the mean relative error is below
    1e-4 (float32 against float64 shading: ~1e-7 to 1e-5 here) and at most 2 of them (or
    0.1 %: edge pixels) are off by more than 1e-3."""
    assert peer_img.shape == ours.shape, (peer_img.shape, ours.shape)
    covered = (np.abs(ours).max(axis=-1) > 0) | (np.abs(peer_img).max(axis=-1) > 0)
    assert covered.mean() > min_covered, covered.mean()
    rel = _relative_error(peer_img, ours)[covered]
    off = rel > 1e-3
    assert off.sum() <= max(2, 0.001 * covered.sum()), (off.sum(), covered.sum(), np.sort(rel)[-5:])
    assert rel.mean() < 1e-4, rel.mean()


# ----------------------------------------------------------------------------- forward


@needs_peer
@pytest.mark.parametrize("name", ["box_on_plane", "stairs", "grazing_light", "area_light"])
def test_forward_image_matches_penumbra(name):
    """Point, spot, directional and rect lights (emitter geometry included), a non-square
    image (width and height not swapped) with row 0 at the top."""
    scene = load(name, width=80, height=56)
    ours = render(scene, "forward", {}).color
    with peer.ForwardPeer(scene) as p:
        theirs = p.frame()
        assert theirs.dtype == np.float32 and theirs.shape == (56, 80, 3)
        assert_same_image(theirs, ours)
        again = p.frame()  # the buffers are reused: the same frame again
        assert np.array_equal(again, theirs)


@needs_peer
def test_forward_ambient_and_a_broad_highlight():
    """box_on_plane with ambient light and a strong, broad Blinn-Phong lobe on every
    material (the library's highlights cover few pixels)."""
    scene = load("box_on_plane", width=64, height=64)
    shiny = {k: dataclasses.replace(m, specular=(0.4, 0.3, 0.2), exponent=6.0) for k, m in scene.materials.items()}
    scene = dataclasses.replace(scene, materials=shiny, ambient=(0.03, 0.02, 0.01))
    ours = render(scene, "forward", {}).color
    with peer.ForwardPeer(scene) as p:
        assert_same_image(p.frame(), ours)


@needs_peer
@pytest.mark.parametrize("origin, lit", [((0.0, 2.5, 3.0), True), ((0.0, 8.0, 3.0), False)])
def test_forward_emitter_glows_on_its_front_only(origin, lit):
    """area_light's panel emits downwards: seen from below it glows (radiance 15), seen
    from above it is black, in both renderers."""
    scene = load("area_light", width=64, height=48)
    cam = dataclasses.replace(scene.camera, origin=origin, target=(0.0, 4.0, 0.0))
    scene = dataclasses.replace(scene, camera=cam)
    ours = render(scene, "forward", {}).color
    assert bool(ours.max() == 15.0) is lit  # the panel is in view, lit or black as it faces
    with peer.ForwardPeer(scene) as p:
        assert_same_image(p.frame(), ours, min_covered=0.05)


@needs_peer
def test_forward_peer_is_not_blind_to_a_mirrored_image():
    """The comparison itself has teeth: penumbra's image upside down does not pass."""
    scene = load("box_on_plane", width=64, height=64)
    ours = render(scene, "forward", {}).color
    with peer.ForwardPeer(scene) as p:
        theirs = p.frame().copy()
    with pytest.raises(AssertionError):
        assert_same_image(theirs[::-1], ours)


@needs_peer
def test_forward_peer_refuses_an_environment():
    with pytest.raises(ValueError, match="environment"):
        peer.ForwardPeer(load("env_mirrors", width=16, height=16))


# ----------------------------------------------------------------------------- raster cases


def _penumbra_coverage(case: str, mode: str, res: int):
    """(fragments, covered mask) of penumbra's draw in the bench's pipeline state
    (without culling, fragments counts the sphere's hidden back faces too)."""
    pos, _, tris, view_proj = case_geometry(case)
    fb = Framebuffer.create(res, res)
    state = DEPTH_ONLY if mode == "depth" else PipelineState(cull=Cull.NONE)
    n = draw(fb, pos, tris, view_proj, state).fragments
    return n, fb.depth < 1.0


@needs_peer
@pytest.mark.parametrize("case", ["quad", "sphere20k"])
@pytest.mark.parametrize("mode", bench.MODES)
def test_raster_covers_the_pixels_penumbra_covers(case, mode):
    res = 72
    n, mask = _penumbra_coverage(case, mode, res)
    with peer.RasterPeer(case, mode, res) as p:
        p.frame()
        depth = p.depth()
    assert depth.shape == (res, res)
    assert int((depth < 1.0).sum()) == int(mask.sum())
    assert np.array_equal(depth < 1.0, mask)
    if mode == "depth":  # back faces culled: one fragment per covered pixel
        assert int(mask.sum()) == n
    if case == "quad":
        assert n == res * res


def _penumbra_lambert(case: str, res: int) -> np.ndarray:
    """(res, res, 3) penumbra's shading of the bench's shaded frame: interpolated unit
    normals, rasterizer.shading's direct light from the peer's (= bench_raster's) light."""
    pos, nrm, tris, view_proj = case_geometry(case)
    fb = Framebuffer.create(res, res)
    vis = draw(fb, pos, tris, view_proj, PipelineState(cull=Cull.NONE))
    frags = Fragments(vis)
    n = frags.interpolate(tris, nrm, np.float32, unit=True)
    p = frags.interpolate(tris, pos, np.float64)
    emitters = build_emitters([DirectionalLight(peer.RASTER_LIGHT_DIRECTION, peer.RASTER_IRRADIANCE)])
    rad = direct_radiance(p, n, peer.RASTER_EYE, np.zeros(len(frags), np.int32),
                          np.full((1, 3), peer.RASTER_ALBEDO), np.zeros((1, 3)), np.ones(1), emitters)[:, 0]
    img = np.zeros((res * res, 3), np.float32)
    img[frags.pixels] = rad
    return img.reshape(res, res, 3)


def test_raster_light_is_bench_rasters():
    """The peer's shaded-frame light and albedo are the literals of harness.bench."""
    source = inspect.getsource(bench)
    assert f"DirectionalLight({peer.RASTER_LIGHT_DIRECTION}, {peer.RASTER_IRRADIANCE})" in source
    assert f"np.full((1, 3), {peer.RASTER_ALBEDO})" in source
    assert f"({', '.join(map(str, peer.RASTER_EYE))})" in source


@needs_peer
@pytest.mark.parametrize("case", ["quad", "sphere20k"])
def test_shaded_raster_frame_is_penumbras_lambert(case):
    res = 64
    with peer.RasterPeer(case, "shaded", res) as p:
        p.frame()
        rgba = p.color()
    assert rgba.shape == (res, res, 4)
    assert np.all(rgba[..., 3] == 1.0)
    assert_same_image(rgba[..., :3], _penumbra_lambert(case, res))
    if case == "quad":  # the analytic value: albedo/π · E · cosθ with n = +z
        to_light = -np.asarray(peer.RASTER_LIGHT_DIRECTION) / np.linalg.norm(peer.RASTER_LIGHT_DIRECTION)
        want = peer.RASTER_ALBEDO / math.pi * peer.RASTER_IRRADIANCE[0] * to_light[2]
        assert np.allclose(rgba[..., :3], want, rtol=1e-5)


@needs_peer
def test_depth_frame_has_no_colour():
    with peer.RasterPeer("quad", "depth", 16) as p:
        with pytest.raises(ValueError):
            p.color()


# ----------------------------------------------------------------------------- CLI


@needs_peer
def test_cli_raster_peer_text(penumbra):
    r = penumbra("bench", "raster", "--peer", "--res", 64, "--repeats", 1, "--case", "quad", "--case", "sphere20k")
    assert r.rc == 0 and r.err == "", r.err
    header, *lines = r.out.splitlines()
    assert header.startswith("peer: llvmpipe")
    assert [line.split()[:2] for line in lines] == [[c, m] for c in ("quad", "sphere20k") for m in bench.MODES]
    for line in lines:
        assert "penumbra" in line and "llvmpipe" in line and "× llvmpipe" in line and "64²" in line


@needs_peer
def test_cli_raster_peer_json(penumbra):
    r = penumbra("bench", "raster", "--peer", "--res", 32, "--repeats", 2, "--case", "quad", "--json")
    assert r.rc == 0 and r.err == "", r.err
    rows = r.json()
    assert [(x["case"], x["mode"]) for x in rows] == [("quad", m) for m in bench.MODES]
    for x in rows:
        assert x["fragments"] == 32 * 32 and x["repeats"] == 2
        assert "llvmpipe" in x["peer"]
        assert x["peer_ms_min"] <= x["peer_ms_median"] and x["ms_min"] <= x["ms_median"]
        assert x["peer_ratio"] == pytest.approx(x["ms_median"] / x["peer_ms_median"], rel=1e-12)
        assert x["fragments_per_s"] == pytest.approx(x["fragments"] / (x["ms_median"] / 1e3), rel=1e-9)


def _canned_techniques(res, repeats=5, progress=None):
    """bench_techniques' rows, without rendering anything (the CLI tests' stand-in)."""
    rows = [
        {"case": "mirror", "scene": "box_on_plane", "res": res, "params": {}, "ms_median": 30.0, "repeats": repeats},
        {"case": "forward", "scene": "box_on_plane", "res": res, "params": {}, "ms_median": 10.0, "repeats": repeats},
        {"case": "pcss", "scene": "area_light", "res": res, "params": {}, "ms_median": 12.0, "repeats": repeats},
        {"case": "shadow_map bias sweep ×32", "scene": "grazing_light", "res": res, "params": {},
         "ms_median": 40.0, "single_render_ms": 20.0, "ratio": 2.0, "repeats": repeats},
    ]
    for row in rows:
        if progress:
            progress(row)
    return rows


@needs_peer
def test_cli_techniques_peer(penumbra, monkeypatch):
    """The forward (llvmpipe) row is measured for real (box_on_plane at 48²) beside
    penumbra's forward; the other rows are canned."""
    monkeypatch.setattr(bench, "bench_techniques", _canned_techniques)
    r = penumbra("bench", "techniques", "--peer", "--res", 48, "--repeats", 1, "--json")
    assert r.rc == 0 and r.err == "", r.err
    rows = r.json()
    assert [x["case"] for x in rows] == ["mirror", "forward", "forward (llvmpipe)", "pcss",
                                         "shadow_map bias sweep ×32"]
    by = {x["case"]: x for x in rows}
    gl = by["forward (llvmpipe)"]
    assert gl["scene"] == "box_on_plane" and gl["res"] == 48 and "llvmpipe" in gl["peer"]
    assert gl["ms_median"] > 0 and gl["penumbra_ms_median"] > 0
    assert gl["peer_ratio"] == pytest.approx(gl["penumbra_ms_median"] / gl["ms_median"], rel=1e-12)
    assert gl["rel_forward"] == pytest.approx(1.0 / gl["peer_ratio"], rel=1e-12)
    assert gl["target_peer_ratio"] == 1.0
    assert by["mirror"]["rel_forward"] == pytest.approx(3.0) and by["mirror"]["target_rel_forward"] == 2.5

    r = penumbra("bench", "techniques", "--peer", "--res", 48, "--repeats", 1)
    assert r.rc == 0 and r.err == "", r.err
    header, *lines = r.out.splitlines()
    assert header.startswith("peer: llvmpipe")
    line = next(x for x in lines if x.startswith("forward (llvmpipe)"))
    assert "× forward" in line and "× llvmpipe" in line and "target ≤ 1×" in line
    assert "3.00× forward  (target ≤ 2.5×: missed)" in next(x for x in lines if x.startswith("mirror"))


@pytest.mark.parametrize("what", ["raster", "techniques"])
def test_cli_peer_missing_is_one_line_and_exit_2(penumbra, monkeypatch, what):
    def nothing(*a, **k):
        raise AssertionError("benchmarked without a peer")

    monkeypatch.setattr(peer, "available", lambda: (False, f"the llvmpipe peer needs moderngl: {peer.INSTALL_HINT}"))
    monkeypatch.setattr(bench, "bench_techniques", nothing)
    monkeypatch.setattr(bench, "bench_raster", nothing)
    r = penumbra("bench", what, "--peer", "--res", 32, "--repeats", 1)
    assert_user_error(r, "--peer", "pip install 'penumbra[peer]'", "libegl1 libegl-mesa0 libgl1-mesa-dri")


def test_cli_peer_for_ground_truth_is_a_user_error(penumbra):
    assert_user_error(penumbra("bench", "ground-truth", "--peer"), "--peer")


def test_available_without_moderngl(monkeypatch):
    """available()'s reason says how to get the peer when moderngl is missing."""
    monkeypatch.setitem(sys.modules, "moderngl", None)  # import moderngl → ImportError
    peer._probe.cache_clear()
    try:
        ok, why = peer.available()
    finally:
        peer._probe.cache_clear()
    assert not ok
    assert "moderngl" in why and peer.INSTALL_HINT in why


def _stairs_lookup_inputs():
    """stairs' spot-light depth map and the camera fragments' (s, t, D_ref) in it, the
    samples inside the map (GL clamps to the edge, penumbra's border is depth 1)."""
    from rasterizer import shadowmaps
    from rasterizer.passes import open_frame

    scene = load("stairs")
    c = open_frame(scene, "phong")
    pos = c.surface.position
    sm = shadowmaps.render_depth(c.view.geo, scene, 0, 1024, receivers=pos)
    r = sm.depth.shape[1]
    h = np.concatenate([pos, np.ones((len(pos), 1))], axis=1) @ sm.view_proj[0].T
    xw, yw = (h[:, 0] / h[:, 3] + 1) * 0.5 * r, (1 - h[:, 1] / h[:, 3]) * 0.5 * r
    z = np.clip((h[:, 2] / h[:, 3] + 1) * 0.5, 0, 1).astype(np.float32)
    inside = (h[:, 3] > 0) & (xw > 1) & (xw < r - 1) & (yw > 1) & (yw < r - 1)
    return sm, pos[inside], np.column_stack([xw[inside] / r, yw[inside] / r, z[inside]])


@needs_peer
def test_bilinear_depth_compare_matches_llvmpipes_sampler2dshadow():
    """pcf_filter = "bilinear" against GL's own LINEAR depth-compare sampler on the same
    depth map (stairs at bias 0): every fragment within llvmpipe's fixed-point filter
    weights (1/256), most of them partially lit (a real filter is compared); nearest
    compares agree but for float ties."""
    from rasterizer import shadowlookup

    sm, pos, coords = _stairs_lookup_inputs()
    assert len(pos) > 30000
    ours = shadowlookup.lookup(sm, pos, pcf_filter="bilinear")
    theirs = peer.shadow_compare(sm.depth[0], coords)
    assert np.abs(ours - theirs).max() <= 1 / 256
    assert np.mean((ours > 0) & (ours < 1)) > 0.5
    nearest = shadowlookup.lookup(sm, pos)
    assert (nearest != peer.shadow_compare(sm.depth[0], coords, linear=False)).sum() <= 10
