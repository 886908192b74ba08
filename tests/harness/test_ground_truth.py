"""Mitsuba ground truth against the rasterizer: registration, units, BSDF, env mapping,
cache. These compare against Mitsuba itself (marker `mitsuba`)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from harness import metrics
from harness.cache import ReferenceCache
from harness.mitsuba_scene import to_mitsuba
from harness.oracle import environment_reflection, hard_visibility, primary
from harness.reference import ReferenceSettings, oracles, reference
from rasterizer import render
from rasterizer.texture_sampling import sample_equirect
from scenes import shapes
from scenes.model import (Camera, DirectionalLight, Environment, Material, Object, PointLight, RectLight, Scene,
                          SphereLight, SpotLight)

pytestmark = pytest.mark.mitsuba

FLOAT32_RELMSE = (4 * 2.0**-24) ** 2  # relMSE of a 4-ulp relative difference in float32
# The same formulas evaluated in float32 (Mitsuba) and float64 (the rasterizer) at the same
# pixel centre: ~30 ulp relative (spot falloff's acos, normalized vectors). A point light
# at pixel centres is deterministic (noise floor 0), so this is the bound then.
FLOAT32_RENDER_RELMSE = (30 * 2.0**-24) ** 2


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


def place(name, mesh, material, translate=(0, 0, 0), rotate=(0, 0, 0), scale=(1, 1, 1)):
    m = shapes.compose_transform(translate, rotate, scale)
    return Object(name, "mesh", {}, m, material, shapes.transform_mesh(mesh, m))


def asymmetric_scene(size=(96, 72)):
    """Off-centre camera, objects in one corner and across the frame, nothing symmetric."""
    cam = Camera((1.3, 2.1, 5.2), (0.6, 0.3, -0.4), (0.05, 1, 0), 41.0, 0.1, 50.0, *size)
    mats = {"a": Material("a", (0.7, 0.6, 0.5)), "b": Material("b", (0.2, 0.5, 0.8))}
    objects = (
        place("floor", shapes.plane((9.0, 7.0)), "a", (0.4, 0, -0.6)),
        place("box", shapes.box((0.8, 1.2, 0.5)), "b", (-1.2, 0.6, 0.3), (0, 23, 0)),
        place("ball", shapes.icosphere(0.55, 3), "b", (1.5, 0.55, -0.9)),
        place("ring", shapes.torus(0.6, 0.18, 32, 16), "a", (0.2, 1.4, -1.6), (60, 10, 0)),
    )
    return Scene("asym", "test", (), cam, (PointLight((2.0, 4.0, 1.5), (30.0, 30.0, 30.0)),), mats, objects)


def test_registration_object_ids_agree_at_pixel_centres(mi, tmp_path):
    scene = asymmetric_scene()
    ms = to_mitsuba(mi, scene, tmp_path)
    hit = primary(mi, ms, scene)
    frame = render(scene)
    agree = frame.object_id == hit.object_id
    assert agree.mean() >= 0.999
    # Any mismatch sits where an edge passes: next to a change of object id.
    edges = ~metrics.valid_mask(frame.object_id, frame.object_id, edge_px=1) | (frame.object_id < 0)
    assert np.all(edges[~agree])
    both = agree & hit.hit
    np.testing.assert_allclose(frame.depth[both], hit.depth[both], atol=1e-6)
    np.testing.assert_allclose(frame.position[both], hit.position[both], atol=1e-4)


def plane_scene(size=48):
    cam = Camera((0.4, 3.0, 2.5), (0.0, 0.0, 0.0), (0, 1, 0), 60.0, 0.1, 50.0, size, size)
    mats = {"floor": Material("floor", (0.7, 0.5, 0.3))}
    light = PointLight((1.0, 2.0, -0.5), (30.0, 20.0, 10.0))
    return Scene("plane", "test", (), cam, (light,), mats, (place("floor", shapes.plane((30.0, 30.0), 2), "floor"),))


def closed_form(light, albedo, p):
    d = np.asarray(light.position) - p
    r2 = (d**2).sum(-1)
    cos = d[..., 1] / np.sqrt(r2)
    return np.asarray(light.intensity) * np.asarray(albedo) * (cos / (math.pi * r2))[..., None]


def test_units_diffuse_plane_under_point_light(mi, tmp_path):
    scene = plane_scene()
    cache = ReferenceCache(tmp_path / "cache")
    ref = reference(mi, scene, ReferenceSettings(spp=64, seeds=4), cache)
    frame = render(scene)
    # Rasterizer vs the path-traced reference: within 2× the reference's noise floor.
    floor = metrics.noise_floor(ref.mean, ref.variance)
    error = metrics.relmse(frame.color, ref.mean).value
    assert error <= 2 * floor + FLOAT32_RENDER_RELMSE, (error, floor)
    # Oracle side: the closed form at Mitsuba's own hit points equals the rasterizer.
    ms = to_mitsuba(mi, scene, tmp_path)
    hit = primary(mi, ms, scene)
    expected = closed_form(scene.lights[0], (0.7, 0.5, 0.3), hit.position.astype(np.float64))
    np.testing.assert_allclose(frame.color[hit.hit], expected[hit.hit], rtol=1e-4)


def test_blinn_phong_bsdf_matches_the_rasterizer_within_noise(mi, tmp_path):
    cam = Camera((0.0, 0.3, 3.2), (0.0, 0.0, 0.0), (0, 1, 0), 40.0, 0.1, 20.0, 64, 64)
    mats = {"shiny": Material("shiny", (0.4, 0.3, 0.2), (0.5, 0.5, 0.5), 30.0)}
    light = PointLight((1.5, 2.0, 3.0), (25.0, 25.0, 25.0))
    scene = Scene("bp", "test", (), cam, (light,), mats, (place("ball", shapes.icosphere(1.0, 5), "shiny"),))
    ref = reference(mi, scene, ReferenceSettings(spp=256, seeds=4), ReferenceCache(tmp_path / "cache"))
    frame = render(scene)
    ms = to_mitsuba(mi, scene, tmp_path)
    hit = primary(mi, ms, scene)
    inner = metrics.valid_mask(frame.object_id, hit.object_id, edge_px=1)
    assert inner.sum() > 1000
    floor = metrics.noise_floor(ref.mean, ref.variance, inner)
    error = metrics.relmse(frame.color, ref.mean, inner).value
    # Pixel centres under a point light: no noise. Elsewhere the two agree to ~1e-11, but
    # on the shading terminator (interpolated normal facing the light, geometric surface
    # not) Mitsuba's shadow ray starts below the surface and is blocked: a handful of
    # pixels at ~0.1 % of the peak radiance, relMSE ~3e-7 over the ball. 1e-6 bounds that.
    assert error <= 2 * floor + 1e-6, (error, floor)
    assert frame.color[inner].max() > 3 * np.median(frame.color[inner])  # a real highlight is compared


def one_hot_env_scene(size=64):
    h, w = 32, 64
    img = np.full((h, w, 3), 0.05, np.float32)
    img[11, 40] = 400.0  # one bright texel, off the axes
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), (0, 1, 0), 35.0, 0.1, 20.0, size, size)
    mats = {"mirror": Material("mirror", (0.0, 0.0, 0.0), mirror=(1.0, 1.0, 1.0))}
    env = Environment("file", img)
    return Scene("onehot", "test", (), cam, (), mats, (place("ball", shapes.icosphere(1.0, 6), "mirror"),), env)


def test_one_hot_environment_lands_on_the_same_pixel_everywhere(mi, tmp_path):
    scene = one_hot_env_scene()
    ms = to_mitsuba(mi, scene, tmp_path)
    hit = primary(mi, ms, scene)
    oracle_img = environment_reflection(mi, ms, scene, hit)
    ref = reference(mi, scene, ReferenceSettings(spp=64, seeds=2), ReferenceCache(tmp_path / "cache"))
    frame = render(scene)
    # The rasterizer's own equirect lookup along its reflection vectors.
    i = -(np.asarray(scene.camera.origin) - frame.position.astype(np.float64))
    i /= np.linalg.norm(i, axis=-1, keepdims=True)
    n = frame.normal.astype(np.float64)
    r = i - 2 * n * np.einsum("hwc,hwc->hw", n, i)[..., None]
    raster_img = np.where((frame.object_id == 0)[..., None], sample_equirect(scene.environment.image, r), 0)

    def peak(img):
        lum = img.sum(axis=-1) * (hit.object_id == 0)
        return np.unravel_index(np.argmax(lum), lum.shape)

    p_oracle, p_ref, p_raster = peak(oracle_img), peak(ref.mean), peak(raster_img)
    assert oracle_img.sum(-1)[p_oracle] > 10  # the bright texel is seen
    assert max(abs(a - b) for a, b in zip(p_oracle, p_ref)) <= 1
    assert max(abs(a - b) for a, b in zip(p_oracle, p_raster)) <= 1


def test_hard_visibility_oracle_is_exact_on_a_box_shadow(mi, tmp_path):
    # A box over a plane, light straight above: the shadow is the box's footprint.
    cam = Camera((0.0, 6.0, 0.01), (0.0, 0.0, 0.0), (0, 0, -1), 50.0, 0.1, 50.0, 64, 64)
    mats = {"w": Material("w", (0.5, 0.5, 0.5))}
    scene = Scene("shadow", "test", (), cam, (PointLight((0.0, 1e4, 0.0), (1e8,) * 3),), mats,
                  (place("floor", shapes.plane((8.0, 8.0)), "w"), place("box", shapes.box((1.0, 0.2, 1.0)), "w", (0, 1, 0))))
    ms = to_mitsuba(mi, scene, tmp_path)
    hit = primary(mi, ms, scene)
    vis = hard_visibility(mi, ms, scene, hit)[0]
    floor = hit.object_id == 0
    p = hit.position
    under = (np.abs(p[..., 0]) < 0.5 - 1e-3) & (np.abs(p[..., 2]) < 0.5 - 1e-3)
    outside = (np.abs(p[..., 0]) > 0.5 + 1e-3) | (np.abs(p[..., 2]) > 0.5 + 1e-3)
    assert np.all(vis[floor & under] == 0) and np.all(vis[floor & outside] == 1)
    assert np.all(vis[hit.object_id == 1] == 1)  # the box top sees the light


def test_second_call_is_cached_and_a_failed_render_leaves_no_entry(mi, tmp_path):
    scene = plane_scene(32)
    cache = ReferenceCache(tmp_path / "cache")
    settings = ReferenceSettings(spp=8, seeds=2)
    first = reference(mi, scene, settings, cache)
    second = reference(mi, scene, settings, cache)
    assert not first.cached and second.cached
    np.testing.assert_array_equal(first.mean, second.mean)
    # A changed setting is another entry; a render that dies leaves nothing readable.
    import harness.reference as module

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    original = module._render_reference
    module._render_reference = boom
    try:
        with pytest.raises(KeyboardInterrupt):
            reference(mi, scene, ReferenceSettings(spp=16, seeds=2), cache)
    finally:
        module._render_reference = original
    assert cache.info()["entries"] == 1
    assert not reference(mi, scene, ReferenceSettings(spp=16, seeds=2), cache).cached


def test_oracles_are_cached_with_per_light_planes(mi, tmp_path):
    scene = asymmetric_scene((40, 30))
    cache = ReferenceCache(tmp_path / "cache")
    a = oracles(mi, scene, ReferenceSettings(area_samples=4), cache)
    b = oracles(mi, scene, ReferenceSettings(area_samples=4), cache)
    assert not a.cached and b.cached
    assert a.hard.shape == (1, 30, 40) and a.facing.dtype == bool
    np.testing.assert_array_equal(a.hard, b.hard)
    np.testing.assert_array_equal(a.object_id, b.object_id)


@pytest.mark.parametrize("light", [
    SpotLight((0.3, 2.5, 0.2), tuple(np.array([-0.2, -1.0, -0.1]) / np.linalg.norm([-0.2, -1.0, -0.1])),
              (20.0, 20.0, 20.0), 35.0, 15.0),
    DirectionalLight(tuple(np.array([0.4, -1.0, 0.3]) / np.linalg.norm([0.4, -1.0, 0.3])), (2.0, 1.5, 1.0)),
], ids=["spot", "directional"])
def test_units_spot_and_directional_lights_match_mitsuba(mi, tmp_path, light):
    """The rasterizer's spot falloff is Mitsuba's (linear in angle) and the directional
    light's irradiance is Mitsuba's: a diffuse plane agrees within the reference noise."""
    base = plane_scene(48)
    scene = Scene("lit", "test", (), base.camera, (light,), base.materials, base.objects)
    ref = reference(mi, scene, ReferenceSettings(spp=64, seeds=4), ReferenceCache(tmp_path / "cache"))
    frame = render(scene)
    floor = metrics.noise_floor(ref.mean, ref.variance)
    error = metrics.relmse(frame.color, ref.mean).value
    # Pixel centres under a point-like light: no noise at all; float32 evaluation is the bound.
    assert error <= 2 * floor + FLOAT32_RENDER_RELMSE, (error, floor)
    assert frame.color.max() > 0.05  # the light reaches the plane


def half_plane_visibility(mi, tmp_path, light, seed: int):
    """(primary hit, V, σ) of `light` (centred over the origin at y = 4) from a floor
    seen from above (48², 90°), with a half-plane occluder at y = 2 over x < 0; 256
    stratified samples."""
    from harness.oracle import area_visibility

    cam = Camera((0.0, 1.5, 0.0), (0.0, 0.0, 0.0), (0, 0, -1), 90.0, 0.05, 50.0, 48, 48)
    mats = {"w": Material("w", (0.5, 0.5, 0.5))}
    plate = place("plate", shapes.plane((10.0, 40.0)), "w", (-5.0, 2.0, 0.0), (180, 0, 0))
    scene = Scene("half_plane", "test", (), cam, (light,), mats,
                  (place("floor", shapes.plane((40.0, 40.0)), "w"), plate))
    ms = to_mitsuba(mi, scene, tmp_path)
    hit = primary(mi, ms, scene)
    v, sigma = area_visibility(mi, ms, scene, hit, 0, samples=256, seed=seed)
    return hit, v, sigma


def test_area_light_visibility_is_the_analytic_ramp_behind_a_half_plane(mi, tmp_path):
    """A 2×2 rect light at y = 4 over a floor; a half-plane occluder at y = 2 covers x < 0.
    From a floor point at x0 the light is blocked where x < −x0: V = (1 + x0)/2 for
    |x0| ≤ 1 (the occluder sits exactly half way)."""
    light = RectLight((0.0, 4.0, 0.0), (2.0, 0.0, 0.0), (0.0, 0.0, 2.0), (1.0, 1.0, 1.0))
    assert light.normal[1] < 0
    hit, v, sigma = half_plane_visibility(mi, tmp_path, light, seed=3)
    floor = hit.object_id == 0
    x0 = hit.position[..., 0].astype(np.float64)
    inside = floor & (np.abs(x0) < 0.9)
    expected = (1 + x0) / 2
    assert inside.sum() > 200
    # Stratified: far better than the binomial σ, which bounds it.
    np.testing.assert_allclose(v[inside], expected[inside], atol=2.0 / 16)
    assert np.abs(v[inside] - expected[inside]).mean() < 0.02
    assert np.all(sigma[inside] <= 0.5 / 16 + 1e-6)
    far = floor & (x0 > 1.1)
    assert far.any() and np.all(v[far] == 1.0)


def test_sphere_light_visibility_is_the_disc_segment_behind_a_half_plane(mi, tmp_path):
    """A sphere light (radius 0.5) centred at y = 4 over a floor; a half-plane occluder
    at y = 2 covers x < 0. From a floor point at x0 the cone the sphere subtends meets the
    occluder's plane, half way, in a disc of radius R = (d/2)·tan θ (sin θ = 0.5/d, d
    the distance to the centre) centred at x0/2: the light's visible share is the share
    of that disc at x > 0, 1 − (acos c − c·√(1 − c²))/π with c = x0 / (2R) (exact for a
    vanishing cone; the cone here is 7° wide at most, its section an ellipse within 1 %)."""
    hit, v, sigma = half_plane_visibility(mi, tmp_path, SphereLight((0.0, 4.0, 0.0), 0.5, (1.0, 1.0, 1.0)), seed=5)
    floor = hit.object_id == 0
    x0 = hit.position[..., 0].astype(np.float64)
    d = np.hypot(x0, 4.0)
    radius = d / 2 * np.tan(np.arcsin(0.5 / d))
    c = np.clip(x0 / (2 * radius), -1.0, 1.0)
    expected = 1 - (np.arccos(c) - c * np.sqrt(1 - c * c)) / np.pi
    ramp = floor & (np.abs(c) < 0.95)
    assert ramp.sum() > 40
    np.testing.assert_allclose(v[ramp], expected[ramp], atol=2.0 / 16)
    assert np.abs(v[ramp] - expected[ramp]).mean() < 0.03
    lit, dark = floor & (c >= 1.0) & (x0 < 1.5), floor & (c <= -1.0) & (x0 > -1.5)
    assert lit.any() and dark.any()
    assert np.all(v[lit] == 1.0) and np.all(v[dark] == 0.0)
    assert np.all(sigma[floor] <= 0.5 / 16 + 1e-6) and np.isnan(v[~hit.hit]).all()


def test_library_torus_really_shadows_itself(mi, tmp_path):
    """The self-shadowing scene must show it: many torus pixels face the light yet are
    blocked by the torus itself (and the floor gets a shadow too)."""
    from scenes import load

    scene = load("torus_self_shadow", width=96, height=96)
    ms = to_mitsuba(mi, scene, tmp_path)
    hit = primary(mi, ms, scene)
    vis = hard_visibility(mi, ms, scene, hit)[0]
    from harness.oracle import facing

    lit_side = facing(scene, hit)[0]
    torus = hit.object_id == 1
    assert (torus & lit_side & (vis == 0)).sum() > 0.1 * torus.sum()
    assert ((hit.object_id == 0) & (vis == 0)).sum() > 100


def test_another_reference_seed_is_an_independent_realization_of_the_noise(mi, tmp_path):
    """seed 1 renders the same scene with other random streams: a different cache entry
    and a different image, whose difference from seed 0's is the two estimates' noise
    (mean of diff² / (var₀ + var₁) ≈ 1: neither the same samples nor another scene)."""
    cam = Camera((0.0, 3.0, 3.0), (0.0, 0.0, 0.0), (0, 1, 0), 60.0, 0.05, 50.0, 32, 32)
    mats = {"w": Material("w", (0.5, 0.5, 0.5))}
    light = RectLight((0.0, 4.0, 0.0), (2.0, 0.0, 0.0), (0.0, 0.0, 2.0), (4.0, 4.0, 4.0))
    box = place("box", shapes.box((1.0, 1.0, 1.0)), "w", (0.0, 0.5, 0.0))
    scene = Scene("seeded", "test", (), cam, (light,), mats, (place("floor", shapes.plane((20.0, 20.0)), "w"), box))
    cache = ReferenceCache(tmp_path / "cache")
    a = reference(mi, scene, ReferenceSettings(spp=32, seeds=4), cache)
    b = reference(mi, scene, ReferenceSettings(spp=32, seeds=4, seed=1), cache)
    assert a.path != b.path and not b.cached
    assert b.meta["seeds"] == ReferenceSettings(seeds=4, seed=1).render_seeds()
    assert not set(b.meta["seeds"]) & set(a.meta["seeds"])
    noisy = (a.variance + b.variance) > 1e-8
    assert noisy.sum() > 300
    ratio = float(((a.mean - b.mean) ** 2)[noisy].mean() / (a.variance + b.variance)[noisy].mean())
    assert 0.5 < ratio < 2.0, ratio
    seeds = [set(ReferenceSettings(seeds=64, seed=s).render_seeds()) for s in range(4)]
    assert all(not seeds[i] & seeds[j] for i in range(4) for j in range(i))
