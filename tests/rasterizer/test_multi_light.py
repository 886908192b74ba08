"""`multi_light`: stratified light samples, parameter validation, the unshadowed sum
against `forward`, hard lights through the inner technique, the reused camera pass, the
4-sample banding, and (marker `mitsuba`) convergence to the area-light oracle's V."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rasterizer import render
from rasterizer.techniques import TechniqueError, registry
from rasterizer.techniques import multi_light as ml
from scenes.loader import load
from scenes.model import SphereLight

TECH = "multi_light"


def area_scene(size=64, keep=("floor",)):
    """The library area_light scene; keep: objects kept (None: all)."""
    scene = load("area_light", size, size)
    if keep is None:
        return scene
    return dataclasses.replace(scene, objects=tuple(o for o in scene.objects if o.name in keep))


# --- samples ---------------------------------------------------------------------------


def test_grid_shape_exact_count():
    assert ml.grid_shape(1) == (1, 1)
    assert ml.grid_shape(16) == (4, 4)
    assert ml.grid_shape(1024) == (32, 32)
    assert ml.grid_shape(12) == (3, 4)
    assert ml.grid_shape(7) == (1, 7)


@pytest.mark.parametrize("n", [1, 4, 12, 64])
@pytest.mark.parametrize("pattern", ["jittered", "regular"])
def test_one_sample_per_cell(n, pattern):
    uv = ml.unit_samples(n, pattern, seed=3)
    a, b = ml.grid_shape(n)
    assert uv.shape == (n, 2) and (uv >= 0).all() and (uv < 1).all()
    cells = np.floor(uv[:, 0] * a).astype(int) * b + np.floor(uv[:, 1] * b).astype(int)
    assert sorted(cells) == list(range(n))
    if pattern == "regular":
        np.testing.assert_allclose((uv * [a, b]) % 1.0, 0.5)


def test_jitter_is_seeded():
    a = ml.unit_samples(16, "jittered", seed=0)
    np.testing.assert_array_equal(a, ml.unit_samples(16, "jittered", seed=0))
    assert not np.allclose(a, ml.unit_samples(16, "jittered", seed=1))


def test_rect_samples_cover_the_rect_with_its_power():
    light = area_scene().lights[0]
    pos, nrm, power, _ = ml.light_samples(light, 64, "jittered")
    rel = pos - np.asarray(light.position)
    u, v = np.asarray(light.u), np.asarray(light.v)
    assert (np.abs(rel @ u / (u @ u)) <= 0.5).all() and (np.abs(rel @ v / (v @ v)) <= 0.5).all()
    np.testing.assert_allclose(rel @ light.normal, 0, atol=1e-12)
    np.testing.assert_allclose(nrm, np.broadcast_to(light.normal, nrm.shape))
    np.testing.assert_allclose(power.sum(axis=0), np.asarray(light.radiance) * light.area)


def test_sphere_samples_on_the_surface_equal_area():
    light = SphereLight((1.0, 2.0, 3.0), 0.5, (2.0, 2.0, 2.0))
    pos, nrm, power, _ = ml.light_samples(light, 256, "regular")
    np.testing.assert_allclose(np.linalg.norm(pos - light.position, axis=1), 0.5)
    np.testing.assert_allclose(nrm, (pos - light.position) / 0.5, atol=1e-12)
    np.testing.assert_allclose(power.sum(axis=0), 2.0 * 4 * math.pi * 0.25)
    # Equal-area stratification: each octant holds 1/8 of the samples.
    octant = (nrm > 0) @ [1, 2, 4]
    assert (np.bincount(octant, minlength=8) == 32).all()


# --- parameters ------------------------------------------------------------------------


def test_registered_and_validated():
    tech = registry()[TECH]
    p = tech.resolve({})
    assert p["samples"] == 16 and p["inner"] == "shadow_volume" and p["pattern"] == "jittered" and p["seed"] == 0
    for bad in ({"nope": 1}, {"samples": 0}, {"pattern": "halton"}, {"inner": "planar"}, {"mode": "zmiddle"},
                {"volumes": "hull"}, {"resolution": 4}, {"pcf": 0}):
        with pytest.raises(TechniqueError):
            tech.resolve(bad)
    scene = area_scene(16)
    # The other inner technique's parameters are errors, not silently ignored.
    for bad in ({"resolution": 256}, {"bias": 0.01}, {"pcf": 3}, {"normal_offset": 1.0}):
        with pytest.raises(TechniqueError, match="applies to inner=shadow_map"):
            render(scene, TECH, {"samples": 1, **bad})
    for bad in ({"mode": "zfail"}, {"volumes": "triangle"}):
        with pytest.raises(TechniqueError, match="applies to inner=shadow_volume"):
            render(scene, TECH, {"samples": 1, "inner": "shadow_map", **bad})
    with pytest.raises(TechniqueError, match="odd"):
        render(scene, TECH, {"samples": 1, "inner": "shadow_map", "pcf": 2})


# --- shading ---------------------------------------------------------------------------


@pytest.mark.parametrize("inner,shading", [("shadow_volume", "phong"), ("shadow_volume", "gouraud"),
                                           ("shadow_volume", "flat"), ("shadow_map", "phong")])
def test_unoccluded_sum_equals_forward(inner, shading):
    """Nothing occludes the floor: Σ_s direct_s of the regular 4×4 samples is forward's
    16-sample rect light (the same cell centres), and every factor is 1."""
    scene = area_scene(48)
    params = {"samples": 16, "pattern": "regular", "inner": inner}
    if inner == "shadow_map":
        params.update(resolution=64, normal_offset=1.0, slope_bias=1.0)
    f = render(scene, TECH, params, shading)
    ref = render(scene, "forward", {"area_samples": 16}, shading)
    np.testing.assert_allclose(f.color, ref.color, rtol=2e-5, atol=1e-7)
    assert (f.shadow == 1).all()


def test_sphere_light_sum_matches_the_exact_point_equivalent():
    """A uniform sphere fully above a diffuse floor irradiates it as a point light of
    intensity L·π·r² at its centre (what forward uses); the far-side samples add nothing."""
    base = load("mesh_sphere_light", 16, 16)
    scene = dataclasses.replace(base, objects=tuple(o for o in base.objects if o.name == "floor"))
    f = render(scene, TECH, {"samples": 256, "pattern": "regular"})
    ref = render(scene, "forward")
    floor = f.object_id == 0
    np.testing.assert_allclose(f.color[floor], ref.color[floor], rtol=0.01)
    assert (f.shadow[0][floor] == 1).all()


def test_hard_light_is_the_inner_hard_shadow():
    """stairs has only a spot light: one sample, shadow_volume's own hard shadow."""
    scene = load("stairs", 64, 64)
    f = render(scene, TECH, {"samples": 64})
    sv = render(scene, "shadow_volume")
    assert np.isfinite(f.color).all() and np.isfinite(f.shadow).all()
    np.testing.assert_array_equal(f.shadow, sv.shadow)
    np.testing.assert_allclose(f.color, sv.color, rtol=1e-6, atol=1e-7)
    entry = next(p for p in f.passes if p["name"] == "stencil:spot")
    assert "hard light: one sample" in entry["reason"]
    fm = render(scene, TECH, {"inner": "shadow_map", "resolution": 256, "normal_offset": 1.0})
    assert np.isfinite(fm.color).all()
    assert "hard light: one sample" in next(p for p in fm.passes if p["name"] == "shadow_depth+lookup:spot")["reason"]


@pytest.mark.parametrize("inner", ["shadow_volume", "shadow_map"])
def test_camera_pass_once_per_render(inner):
    params = {"samples": 9, "inner": inner, **({"resolution": 64} if inner == "shadow_map" else {})}
    f = render(area_scene(32, None), TECH, params)
    ran = [p["name"] for p in f.passes if p["status"] == "ran"]
    assert ran.count("raster") == 1 and ran.count("interpolate") == 1
    reused = [p for p in f.passes if p["status"] == "reused" and p["name"] == "raster"]
    assert len(reused) == 1 and "9 samples" in reused[0]["reason"]
    name = "stencil:panel" if inner == "shadow_volume" else "shadow_depth+lookup:panel"
    assert "9 light-dependent" in next(p for p in f.passes if p["name"] == name)["reason"]


def test_four_samples_band():
    """4 point lights: a point sees 0, 1, 2, 3 or 4 of them, so the shadow factor takes
    only the five values 0, ¼, ½, ¾, 1 (the lecture's banded 4-light shadow)."""
    f = render(area_scene(64, None), TECH, {"samples": 4})
    values = set(np.unique(f.shadow[0]).tolist())
    assert values == {0.0, 0.25, 0.5, 0.75, 1.0}


# --- against the area-light oracle -------------------------------------------------------


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


def soft(mi, scene, cache, params):
    """(soft-shadow metric values, frame, oracles, penumbra mask (H, W) bool)."""
    from harness.cache import ReferenceCache
    from harness.compare import valid_pixels, soft_metrics
    from harness.reference import ReferenceSettings, oracles

    orc = oracles(mi, scene, ReferenceSettings(area_samples=256), ReferenceCache(cache))
    frame = render(scene, TECH, params)
    v = np.nan_to_num(orc.area[0])
    pen = valid_pixels(frame, orc, 0) & (v > 0.02) & (v < 0.98)
    return {k: m.value for k, m in soft_metrics(scene, frame, orc).items()}, frame, orc, pen


@pytest.mark.mitsuba
def test_converges_to_the_oracle_shadow_volume(mi, tmp_path):
    scene = load("area_light", 128, 128)
    mae, times = {}, {}
    for n in (1, 4, 16, 64, 256, 1024):
        got, frame, orc, pen = soft(mi, scene, tmp_path / "cache", {"samples": n})
        mae[n] = got["penumbra_mae"]
        times[n] = frame.time_s["total"]
        if n == 4:
            band_values = set(np.unique(frame.shadow[0][pen]).tolist())
    sigma_meta = orc.meta["area_sigma_mean"]  # mean σ over every hit pixel (σ = 0 where V is 0 or 1)
    sigma_pen = float(orc.area_sigma[0][pen].mean())  # mean σ over the penumbra pixels
    print("penumbra_mae", mae, "sigma", sigma_meta, sigma_pen, "time_s", times)
    ns = sorted(mae)
    for a, b in zip(ns, ns[1:]):
        assert mae[b] <= mae[a] + sigma_meta, (a, b, mae)
    assert mae[1024] <= 3 * sigma_pen and mae[1024] <= 3 * sigma_meta
    # Banding at 4 samples: five levels only, and far from the oracle.
    assert band_values == {0.0, 0.25, 0.5, 0.75, 1.0}
    assert mae[4] > 5 * mae[256]
    assert times[1024] < 60.0  # seconds, not minutes (≈ 3–6 s measured on 2 busy cores)


@pytest.mark.mitsuba
def test_shadow_map_inner_converges_loosely(mi, tmp_path):
    scene = load("area_light", 128, 128)
    params = {"inner": "shadow_map", "resolution": 256, "normal_offset": 1.0, "slope_bias": 1.0}
    m16, *_ = soft(mi, scene, tmp_path / "cache", {**params, "samples": 16})
    m64, *_ = soft(mi, scene, tmp_path / "cache", {**params, "samples": 64})
    print("shadow_map inner", m16, m64)
    assert m64["penumbra_mae"] < 0.75 * m16["penumbra_mae"] and m64["penumbra_mae"] < 0.03
    assert m64["lit_error"] < 0.01 and m64["umbra_error"] < 0.01


@pytest.mark.mitsuba
def test_sphere_light_converges(mi, tmp_path):
    scene = load("mesh_sphere_light", 96, 96)
    m4, *_ = soft(mi, scene, tmp_path / "cache", {"samples": 4})
    m256, _, orc, pen = soft(mi, scene, tmp_path / "cache", {"samples": 256})
    sigma_pen = float(orc.area_sigma[0][pen].mean())
    print("sphere light", m4, m256, sigma_pen)
    assert m256["penumbra_mae"] < 0.25 * m4["penumbra_mae"] and m256["penumbra_mae"] <= sigma_pen
    assert m256["lit_error"] < 0.005 and m256["umbra_error"] < 0.005
