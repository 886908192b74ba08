"""`spheremap`: OpenGL sphere mapping — the GL_SPHERE_MAP formula, the generated map,
the singular direction, and env metrics against the exact-direction oracle (128²)."""
from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

import scenes
from rasterizer import render, transforms
from rasterizer.techniques import TechniqueError, get, registry
from rasterizer.techniques import spheremap as sm
from rasterizer.texture_sampling import sample_equirect
from scenes import envmaps

SIZE = 128
VIEW = transforms.look_at((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))


def smooth_env():
    """(64, 128, 3) environment whose radiance is 0.5 + 0.5·d (smooth everywhere)."""
    return (0.5 + 0.5 * envmaps.texel_directions(64, 128)).astype(np.float32)


def ring_around_singular(theta, n=64):
    """(n, 3) eye-space unit directions at angle theta from R = (0, 0, −1)."""
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                     -np.cos(theta) * np.ones_like(phi)], axis=-1)


# ----------------------------------------------------------------------------- no Mitsuba


def test_sphere_coords_at_hand_checked_directions():
    d = np.array([[0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 2.5],
                  [1, 1, 0]], np.float64)
    s, t, singular = sm.sphere_coords(d)
    k = 1 / (2 * math.sqrt(2))  # m = 2·√2 for R ⟂ the view axis
    np.testing.assert_allclose(s, [0.5, 0.5 + k, 0.5 - k, 0.5, 0.5, 0.5, 0.75])  # (1, 1, 0)/√2: (1/√2)/(2√2) + ½
    np.testing.assert_allclose(t, [0.5, 0.5, 0.5, 0.5 + k, 0.5 - k, 0.5, 0.75])  # (1, 1, 0)/√2: (1/√2)/(2√2) + ½
    assert not singular.any()
    # A direction at angle θ from the singular one lands at radius ½·cos(θ/2).
    for theta in (0.1, 1.0, 2.0, 3.0):
        s, t, _ = sm.sphere_coords(ring_around_singular(theta, 8))
        np.testing.assert_allclose(np.hypot(s - 0.5, t - 0.5), 0.5 * math.cos(theta / 2), rtol=1e-12)


def test_texel_reflections_invert_the_lookup_formula():
    res = 64
    r, inside = sm.texel_reflections(res)
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 1.0, rtol=1e-12)
    s, t, singular = sm.sphere_coords(r[inside])
    c = (np.arange(res) + 0.5) / res
    cs, ct = np.meshgrid(c, c)
    np.testing.assert_allclose(s, cs[inside], atol=1e-9)
    np.testing.assert_allclose(t, ct[inside], atol=1e-9)
    assert not singular.any()
    assert inside.sum() == pytest.approx(math.pi / 4 * res * res, rel=0.02)
    np.testing.assert_array_equal(r[~inside], np.broadcast_to([0.0, 0.0, -1.0], r[~inside].shape))


def test_generated_map_holds_the_environment_along_the_world_reflection():
    env = smooth_env()
    res = 33  # odd: the centre texel sees the ball's normal (0, 0, 1) exactly
    smap = sm.generate(env, VIEW, res)
    r, inside = sm.texel_reflections(res)
    world = r @ VIEW[:3, :3]
    np.testing.assert_array_equal(smap.image, sample_equirect(env, world))
    # Centre: R_eye = (0, 0, 1) points back at the camera: world = unit(origin − target).
    back = np.array([1.0, 2.0, 3.0]) / math.sqrt(14)
    np.testing.assert_allclose(world[16, 16], back, atol=1e-12)
    np.testing.assert_array_equal(smap.image[16, 16], sample_equirect(env, back))
    # Outside the disc: the rim value, the environment straight ahead (eye −z).
    np.testing.assert_array_equal(smap.rim, sample_equirect(env, -back))
    np.testing.assert_array_equal(smap.image[~inside], np.broadcast_to(smap.rim, smap.image[~inside].shape))
    # Bilinear lookup at a texel centre returns the texel.
    np.testing.assert_allclose(sm.lookup(smap, r[10, 20]), smap.image[10, 20], rtol=1e-6)


def test_singular_direction_is_finite_and_takes_the_rim_value():
    smap = sm.generate(smooth_env(), VIEW, 256)
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -7.0], [0.0, 0.0, 0.0], [1e-300, 0.0, -1.0]])
    with np.errstate(divide="raise", invalid="raise", over="raise"):
        s, t, singular = sm.sphere_coords(d)
        out = sm.lookup(smap, d)
    assert np.isfinite(s).all() and np.isfinite(t).all() and singular.all()
    np.testing.assert_array_equal(out, np.broadcast_to(smap.rim, out.shape))


@pytest.mark.parametrize("res", [256, 1024])
def test_neighbourhood_of_the_singular_direction_is_finite_and_near_the_rim(res):
    smap = sm.generate(smooth_env(), VIEW, res)
    r, inside = sm.texel_reflections(res)
    c = (np.arange(res) + 0.5) / res
    x, y = np.meshgrid(2 * c - 1, 2 * c - 1)
    ring = inside & (np.hypot(x, y) > 1 - 2.0 / res)  # the last ring of texels in the disc
    ring_dev = np.abs(smap.image[ring] - smap.rim).max()
    assert ring_dev < 0.5 * 2 * math.sqrt(2 * 2 / res) + 0.01  # 0.5·(angle of the last ring)
    ring_mean = smap.image[ring].mean(axis=0)
    values = {}
    for theta in (1e-12, 1e-9, 1e-6, 1e-4, 1e-3, 1e-2):
        val = sm.lookup(smap, ring_around_singular(theta))
        assert np.isfinite(val).all()
        # Every tap blends last-ring texels and rim fill: never further from the rim.
        assert np.abs(val - smap.rim).max() <= ring_dev + 1e-6
        # Around the circle the values average to the rim value / the ring average.
        np.testing.assert_allclose(val.mean(axis=0), smap.rim, atol=0.005)
        np.testing.assert_allclose(val.mean(axis=0), ring_mean, atol=0.01)
        values[theta] = val
    # Stable as the direction approaches the singular one (all land on the rim circle).
    np.testing.assert_allclose(values[1e-9], values[1e-4], atol=1e-5)
    np.testing.assert_allclose(values[1e-9], values[1e-2], atol=0.01)


def test_render_env_mirrors_is_finite_with_reflections_on_the_mirrors():
    scene = scenes.load("env_mirrors", 64, 64)
    frame = render(scene, "spheremap", {"resolution": 64})
    assert np.isfinite(frame.color).all() and np.isfinite(frame.reflected).all()
    mirror = frame.object_id >= 0
    assert (frame.reflected[mirror].max(axis=-1) > 0).mean() > 0.99
    assert (frame.reflected[~mirror] == 0).all()
    ran = [p["name"] for p in frame.passes if p["status"] == "ran"]
    assert "spheremap" in ran and "envmap" in ran
    assert [p["status"] for p in frame.passes if p["name"] == "shadow"] == ["skipped"]
    assert frame.time_s["spheremap"] > 0


def test_high_resolution_sphere_map_converges_to_the_equirect_lookup():
    scene = scenes.load("env_mirrors", 64, 64)
    exact = render(scene, "equirect").reflected
    mask = exact.max(axis=-1) > 0
    err = [np.sqrt(np.mean((render(scene, "spheremap", {"resolution": r}).reflected[mask] - exact[mask]) ** 2))
           for r in (64, 256, 1024)]
    assert err[0] > err[1] > err[2]
    assert err[2] < 0.1 * err[0]



@pytest.mark.parametrize("res", [32, 64, 128, 256, 512, 1024])
def test_sphere_map_lookup_error_is_within_the_bilinear_bound_for_its_resolution(res):
    """An absolute ceiling beside the ordering test: the camera looks along world −y, so
    eye +z is world +y, and the environment is L(d) = A + B·d_y per channel (rows of the
    equirect image: A + B·cos θ, exact at the align-corners rows θ_i = π·i/(H − 1)). A
    texel (s, t) of the sphere map then holds f = A + B·R_z = A + B·(1 − 2x² − 2y²),
    x = 2s − 1, y = 2t − 1: a quadratic with f_ss = f_tt = −16B and no cross term, whose
    bilinear interpolation on texels of side h = 1/res errs by at most
        (h²/8)·|f_ss| + (h²/8)·|f_tt| = 4·B·h²
    wherever the four taps lie inside the disc. Plus the environment's own bilinear error
    (linear in θ between rows: B·Δθ²/8 for cos θ) and float32 rounding (a few ulps of
    |A| + |B|). Directions: seeded, uniform on the sphere, kept where every tap is inside
    the disc (ρ = |(x, y)| = sin of the ball normal's angle to eye +z, the taps within
    2√2/res of it). A half-texel offset, a wrong m or a coarser map exceed it."""
    coeff = np.array([[0.5, 0.5], [1.0, 0.25], [0.2, 1.0]])  # (A, B) per channel
    rows = 2049
    theta = np.pi * np.arange(rows) / (rows - 1)
    env = (coeff[:, 0] + coeff[:, 1] * np.cos(theta)[:, None]).astype(np.float32)
    env = np.ascontiguousarray(np.broadcast_to(env[:, None, :], (rows, 8, 3)))
    view = transforms.look_at((0.0, 2.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -1.0))
    np.testing.assert_allclose(sm.eye_to_world(view, np.array([0.0, 0.0, 1.0])), [0.0, 1.0, 0.0], atol=1e-15)
    smap = sm.generate(env, view, res)
    rng = np.random.default_rng(res)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = d + np.array([0.0, 0.0, 1.0])  # the ball normal reflecting I = −z into d
    ok = np.linalg.norm(n, axis=1) > 1e-6
    d, n = d[ok], n[ok] / np.linalg.norm(n[ok], axis=1, keepdims=True)
    rho = np.sqrt(np.clip(1.0 - n[:, 2] ** 2, 0.0, None))
    d = d[rho + 2.0 * np.sqrt(2.0) / res < 1.0]
    assert len(d) > 5000
    got = sm.lookup(smap, d).astype(np.float64)
    want = coeff[:, 0] + coeff[:, 1] * d[:, 2:3]
    h = 1.0 / res
    bound = 4.0 * coeff[:, 1] * h * h + coeff[:, 1] * (np.pi / (rows - 1)) ** 2 / 8.0 \
        + 16.0 * np.finfo(np.float32).eps * coeff.sum(axis=1)
    err = np.abs(got - want).max(axis=0)
    assert np.all(err <= bound), (err, bound)


def test_parameters_are_checked():
    tech = get("spheremap")
    assert tech.resolve({})["resolution"] == 256 and tech.resolve({})["per"] == "pixel"
    for bad in ({"resolution": 2}, {"per": "face"}, {"size": 64}):
        with pytest.raises(TechniqueError):
            tech.resolve(bad)


# ----------------------------------------------------------------------------- against the oracle


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    from harness.cache import ReferenceCache

    return ReferenceCache(tmp_path_factory.mktemp("spheremap") / "cache")


def oracle_of(mi, cache, scene):
    from harness.reference import ReferenceSettings, oracles

    return oracles(mi, scene, ReferenceSettings(area_samples=4), cache)


def env_rmse(frame, orc, extra=None):
    from harness import metrics

    mask = orc.reflective & (frame.object_id == orc.object_id)
    if extra is not None:
        mask &= extra
    assert mask.sum() > 100
    return metrics.env_rmse(frame.reflected, orc.env_reflection, mask).value


def coarse_scene(tmp_path):
    """env_mirrors with its sphere tessellated coarsely (6 rings × 12 segments)."""
    text = pathlib.Path(scenes.load("env_mirrors").path).read_text()
    assert "rings = 48" in text and "segments = 96" in text
    path = tmp_path / "coarse_mirrors.toml"
    path.write_text(text.replace("rings = 48", "rings = 6").replace("segments = 96", "segments = 12"))
    return scenes.load(path, SIZE, SIZE)


@pytest.mark.mitsuba
def test_env_rmse_falls_as_the_sphere_map_grows(mi, cache):
    scene = scenes.load("env_mirrors", SIZE, SIZE)
    orc = oracle_of(mi, cache, scene)
    errors = [env_rmse(render(scene, "spheremap", {"resolution": r}), orc) for r in (32, 64, 128, 256, 512)]
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.15 * errors[0]
    assert errors[-1] > env_rmse(render(scene, "equirect"), orc)  # resampling costs something


@pytest.mark.mitsuba
def test_cube_map_beats_sphere_map_near_the_silhouette_at_equal_texels(mi, cache):
    if "cubemap" not in registry():
        pytest.skip("the cubemap technique is not registered")
    scene = scenes.load("env_mirrors", SIZE, SIZE)
    orc = oracle_of(mi, cache, scene)
    ref = render(scene, "equirect")
    to_eye = np.asarray(scene.camera.origin) - ref.position
    to_eye /= np.linalg.norm(to_eye, axis=-1, keepdims=True)
    grazing = (np.abs(np.einsum("hwc,hwc->hw", ref.normal, to_eye)) < 0.3) & (orc.object_id == 0)
    for r in (32, 64, 128):  # 6r² cube texels vs a (√6·r)² sphere map
        cube = env_rmse(render(scene, "cubemap", {"resolution": r}), orc, grazing)
        sphere = env_rmse(render(scene, "spheremap", {"resolution": round(math.sqrt(6) * r)}), orc, grazing)
        assert cube < 0.5 * sphere, (r, cube, sphere)


@pytest.mark.mitsuba
def test_per_vertex_is_worse_than_per_pixel_on_a_coarse_mirror(mi, cache, tmp_path):
    scene = coarse_scene(tmp_path)
    orc = oracle_of(mi, cache, scene)
    ball = orc.object_id == 0
    pixel = env_rmse(render(scene, "spheremap", {"resolution": 512}), orc, ball)
    vertex = env_rmse(render(scene, "spheremap", {"resolution": 512, "per": "vertex"}), orc, ball)
    assert vertex > 5 * pixel, (pixel, vertex)
