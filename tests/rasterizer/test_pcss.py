"""`pcss`: percentage-closer soft shadows — runs on the library scenes, converges to the
hard shadow map as the light shrinks, contact hardening, parameter errors, and the
penumbra error against the area-light visibility oracle."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import scenes
from rasterizer import render, shadowlookup
from rasterizer.frame import PassLog
from rasterizer.geometry import scene_geometry
from rasterizer.passes import camera_pass, prepare, surface
from rasterizer.techniques import TechniqueError, get
from rasterizer.techniques import pcss
from scenes import shapes
from scenes.model import Camera, Material, Object, RectLight, Scene


def sized(name: str, n: int) -> Scene:
    scene = scenes.load(name)
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=n, height=n))


def place(name, mesh, translate=(0, 0, 0)):
    m = shapes.compose_transform(translate, (0, 0, 0), (1, 1, 1))
    return Object(name, "mesh", {}, m, "m", shapes.transform_mesh(mesh, m))


def fragments(scene: Scene):
    log = PassLog()
    v = prepare(scene, log)
    fb, vis = camera_pass(v, log)
    s = surface(v, vis, "phong", log)
    return v, s, np.ascontiguousarray(v.geo.face_normals[s.frags.tri], np.float64)


@pytest.mark.parametrize("name", ["area_light", "stairs"])
def test_runs_on_library_scenes(name):
    scene = sized(name, 64)
    frame = render(scene, "pcss", {}, "phong")
    assert frame.shadow.shape == (len(scene.lights), 64, 64)
    assert np.isfinite(frame.shadow).all() and frame.color.shape == (64, 64, 3) and np.isfinite(frame.color).all()
    assert frame.shadow.min() >= 0.0 and frame.shadow.max() <= 1.0
    assert frame.shadow.min() < 0.05  # some shadow
    lookups = [p for p in frame.passes if p["name"] == "shadow_lookup"]
    assert len(lookups) == len(scene.lights)
    if name == "area_light":
        # soft: fractional factors exist, and the light's own rect kernel is used
        frac = (frame.shadow > 0.05) & (frame.shadow < 0.95)
        assert frac.sum() > 20
        assert "PCSS" in lookups[0]["reason"] and "1.5×1.5" in lookups[0]["reason"]
    else:
        # a spot light has size 0: the hard result of shadow_map with the same bias
        assert "hard shadow" in lookups[0]["reason"]
        ref = render(scene, "shadow_map", {"bias": 1e-4, "slope_bias": 2.0}, "phong")
        np.testing.assert_array_equal(frame.shadow, ref.shadow)


def test_small_light_converges_to_hard_shadow_map():
    """On one depth map: PCSS with a shrinking light → shadow_map.lookup (pcf 1, same
    bias); at 1e-6 the kernel is inside one texel, so the factors are equal."""
    scene = sized("area_light", 64)
    v, s, nrm = fragments(scene)
    sm, _ = pcss.area_depth(v.geo, scene, 0, 512, 2.0, s.position)
    hard = shadowlookup.lookup(sm, s.position, None, 1e-4, 0.0, 1)
    assert 0.02 < (hard < 0.5).mean() < 0.5  # the map really shadows something
    maes = []
    for size in (0.6, 0.1, 0.01, 1e-6):
        soft = pcss.pcss_lookup(sm, s.position, nrm, size, False, 1e-4)
        maes.append(float(np.abs(soft - hard).mean()))
    assert maes[0] > maes[1] > maes[2] >= maes[3]
    assert maes[3] < 1e-3
    soft = pcss.pcss_lookup(sm, s.position, nrm, 1e-6, False, 1e-4)
    assert (soft == hard).mean() > 0.999
    # light_size 0 through the technique: exactly the hard lookup
    frame = render(scene, "pcss", {"light_size": 0.0, "resolution": 512}, "phong")
    assert "hard shadow" in [p for p in frame.passes if p["name"] == "shadow_lookup"][0]["reason"]


def test_contact_hardening():
    """Two equal plates over a floor under a square light: the lower plate's penumbra is
    narrower, and both match w = (d_r − d_b)/d_b · w_light (Fernando 2005)."""
    a = 1.0
    light = RectLight((0.0, 5.0, 0.0), (a, 0.0, 0.0), (0.0, 0.0, a), (10.0, 10.0, 10.0))
    floor = place("floor", shapes.plane((20.0, 20.0), 4))
    low = place("low", shapes.box((1.0, 0.02, 1.0)), (-1.5, 1.0, 0.0))
    high = place("high", shapes.box((1.0, 0.02, 1.0)), (1.5, 3.0, 0.0))
    cam = Camera((0.0, 8.0, 6.0), (0.0, 0.0, 0.0), (0, 1, 0), 60.0, 0.1, 100.0, 16, 16)
    scene = Scene("plates", "test", (), cam, (light,), {"m": Material("m")}, (floor, low, high))
    geo = scene_geometry(scene)
    receivers = np.array([[x, 0.0, z] for x in (-6.0, 6.0) for z in (-6.0, 6.0)])
    sm, outside = pcss.area_depth(geo, scene, 0, 1024, 2.0, receivers)
    assert outside == 0
    xs = np.linspace(-5.0, 5.0, 2001)
    pts = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], axis=1)
    nrm = np.broadcast_to([0.0, 1.0, 0.0], pts.shape)
    f = pcss.pcss_lookup(sm, pts, nrm, (a, a), False, 1e-4, 16, 64)
    dx = xs[1] - xs[0]
    widths = []
    for lo, hi, d_b in ((-5.0, 0.0, 5.0 - 1.01), (0.0, 5.0, 5.0 - 3.01)):
        sel = (xs > lo) & (xs < hi)
        pen = sel & (f > 0.02) & (f < 0.98)
        widths.append(pen.sum() * dx / 2.0)  # two edges per plate
        expected = (5.0 - d_b) / d_b * a
        assert 0.6 * expected < widths[-1] < 1.4 * expected, (widths[-1], expected)
        assert (f[sel] < 0.02).any() and (f[sel] > 0.98).any()
    assert widths[0] < 0.4 * widths[1]



def ks_discrepancy(u: np.ndarray) -> float:
    """sup over τ of |#{u_i > τ}/N − (1 − τ)/2|: how far the share of offsets u (N,) in
    [−1, 1] beyond any threshold can be from that of the uniform distribution (the
    Kolmogorov–Smirnov distance of the pattern's projection)."""
    x = np.sort((np.asarray(u, np.float64) + 1.0) / 2.0)
    i = np.arange(1, len(x) + 1)
    return float(max(np.max(i / len(x) - x), np.max(x - (i - 1) / len(x))))


@pytest.mark.parametrize("h", [1.0, 3.0])
def test_penumbra_profile_is_the_similar_triangles_visibility_within_the_pattern_discrepancy(h):
    """Absolute ceiling for the penumbra. A thin plate |x| < c (long in z) at height h
    under a square light of side a at height H, its edge parallel to a light side; floor
    points across the edge x = c. Exact visibility: the light points ℓ (along x) whose
    ray meets the plate are [x − (c + x)·H/h, x + (c − x)·H/h], V = 1 − |that ∩
    [−a/2, a/2]| / a. PCSS here is exact but for sampling: the blocker depth is the
    plate's (d_b = H − h, d_r = H), and a filter tap at offset u·(a/2)·(d_r − d_b)/d_b
    is lit exactly when the light point u·a/2 sees the receiver (similar triangles), so
        |f − V| ≤ D + 1/(2·k),
    D the largest KS discrepancy (`ks_discrepancy`) of the filter's and the blocker
    search's x offsets (a search that finds no blocker leaves f = 1, where 1 − V is at
    most the blocker pattern's discrepancy), k the kernel's half width in texels (the
    plate's edge is placed to within one texel of the 2k-texel kernel)."""
    a, big_h, c = 1.0, 5.0, 1.0
    light = RectLight((0.0, big_h, 0.0), (a, 0.0, 0.0), (0.0, 0.0, a), (10.0, 10.0, 10.0))
    floor = place("floor", shapes.plane((20.0, 20.0), 4))
    plate = place("plate", shapes.plane((2 * c, 6.0)), (0.0, h, 0.0))
    cam = Camera((0.0, 8.0, 6.0), (0.0, 0.0, 0.0), (0, 1, 0), 60.0, 0.1, 100.0, 16, 16)
    scene = Scene("plate", "test", (), cam, (light,), {"m": Material("m")}, (floor, plate))
    receivers = np.array([[x, 0.0, z] for x in (-6.0, 6.0) for z in (-6.0, 6.0)])
    sm, outside = pcss.area_depth(scene_geometry(scene), scene, 0, 1024, 2.0, receivers)
    assert outside == 0
    w = a * h / (big_h - h)  # the penumbra's width, centred on the edge's shadow from the light's centre
    xs = np.linspace(c - w, c + 2 * w, 1201)
    pts = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], axis=1)
    nrm = np.broadcast_to([0.0, 1.0, 0.0], pts.shape)
    n_blocker, n_filter = 16, 32  # the technique's defaults
    assert (get("pcss").resolve({})["blocker_samples"], get("pcss").resolve({})["filter_samples"]) == (n_blocker, n_filter)
    f = pcss.pcss_lookup(sm, pts, nrm, (a, a), False, 1e-4, n_blocker, n_filter).astype(np.float64)
    lo, hi = xs - (c + xs) * big_h / h, xs + (c - xs) * big_h / h
    v = 1.0 - np.clip(np.minimum(hi, a / 2) - np.maximum(lo, -a / 2), 0.0, None) / a
    d_r, d_b = big_h, big_h - h
    k = (a / 2) * (d_r - d_b) / (d_b * d_r) / sm.texel_scale  # texel_scale: tan units per texel
    disc = max(ks_discrepancy(pcss.pattern(n_filter, "poisson", False)[:, 0]),
               ks_discrepancy(pcss.blocker_pattern(n_blocker, "poisson", False)[:, 0]))
    assert ((v > 0.05) & (v < 0.95)).sum() > 200 and (v == 0).any() and (v == 1).any()
    assert np.abs(f - v).max() <= disc + 1.0 / (2.0 * k), (np.abs(f - v).max(), disc, k)


def test_parameters():
    tech = get("pcss")
    p = tech.resolve({})
    assert (p["blocker_samples"], p["filter_samples"], p["resolution"]) == (16, 32, 1024)
    assert p["bias"] > 0 and p["slope_bias"] > 0 and p["light_size"] < 0
    with pytest.raises(TechniqueError, match="unknown parameter"):
        tech.resolve({"pcf": 3})
    with pytest.raises(TechniqueError):
        tech.resolve({"pattern": "halton"})
    with pytest.raises(TechniqueError):
        tech.resolve({"filter_samples": 0})


def test_patterns():
    for disc in (False, True):
        pts = pcss.pattern(32, "poisson", disc)
        assert pts.shape == (32, 2) and np.isfinite(pts).all()
        assert np.array_equal(pts, pcss.make_pattern(32, "poisson", disc))  # seeded
        r = np.hypot(pts[:, 0], pts[:, 1]) if disc else np.abs(pts).max(axis=1)
        assert r.max() <= 1.0
        d = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1)) + np.eye(32) * 9
        assert d.min() > 0.12  # well spread (best candidate)
    assert pcss.pattern(16, "grid", False).shape == (16, 2)
    b = pcss.blocker_pattern(16, "poisson", False)
    assert b.shape == (16, 2) and np.all(b[0] == 0.0)


# ----------------------------------------------------------------------------- oracle


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant
    return activate(choose_variant())


@pytest.mark.mitsuba
def test_penumbra_against_area_oracle(mi, tmp_path):
    from harness.cache import ReferenceCache
    from harness.compare import compare
    from harness.reference import ReferenceSettings

    scene = sized("area_light", 128)
    settings = ReferenceSettings(spp=4, seeds=2, area_samples=256)
    cache = ReferenceCache(tmp_path / "cache")
    soft, *_ = compare(mi, scene, "area_light", "pcss", {}, "phong", settings, cache)
    hard, *_ = compare(mi, scene, "area_light", "shadow_map", {"bias": 1e-4, "slope_bias": 2.0}, "phong",
                       settings, cache)
    s, h = soft["metrics"], hard["metrics"]
    assert s["penumbra_mae"] < 0.5 * h["penumbra_mae"]
    assert s["penumbra_rmse"] < 0.6 * h["penumbra_rmse"]
    assert s["umbra_error"] < 0.1
    assert s["lit_error"] < 0.01
