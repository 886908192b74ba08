"""Image-based lighting (rasterizer.ibl): SH9 irradiance against closed forms and
brute-force integrals of the environment as `lookup` evaluates it, the prefiltered
Blinn-Phong term against the BRDF's integral, and its place in the passes (every
technique, every shading mode, unshadowed, once per scene with a memo)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import scenes
from rasterizer import ibl, registry, render
from rasterizer.frame import PassLog, PassMemo
from rasterizer.passes import camera_pass, prepare, surface
from scenes.envmaps import lookup, texel_directions
from scenes.model import Material

L_CONST = np.array([0.75, 0.5, 2.0], np.float32)  # exact in float32


def unit(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def fine_sphere():
    """An independent quadrature of the sphere: midpoints in (θ from +z, φ), 400 × 800;
    → directions (N, 3), solid angles (N,)."""
    n_t, n_p = 400, 800
    th = (np.arange(n_t) + 0.5) * math.pi / n_t
    ph = (np.arange(n_p) + 0.5) * 2 * math.pi / n_p
    st, ct = np.sin(th)[:, None], np.cos(th)[:, None]
    d = np.stack(np.broadcast_arrays(st * np.cos(ph), st * np.sin(ph), ct), axis=-1).reshape(-1, 3)
    w = np.broadcast_to(st * (math.pi / n_t) * (2 * math.pi / n_p), (n_t, n_p)).reshape(-1)
    return d, w


def brute_irradiance(image, normals, sphere):
    """E(n) (K, 3) = ∫ lookup(image, ω) max(0, n·ω) dω by the fine quadrature."""
    d, w = sphere
    radiance = lookup(image, d).astype(np.float64) * w[:, None]
    return np.concatenate([np.maximum(chunk @ d.T, 0.0) @ radiance for chunk in np.array_split(normals, 10)])


def env_of(f, height=64, width=128):
    """(H, W, 3) float32 environment with radiance f(d) (N,) at the texel directions."""
    d = texel_directions(height, width).reshape(-1, 3)
    return np.repeat(f(d)[:, None], 3, axis=1).reshape(height, width, 3).astype(np.float32)


# ----------------------------------------------------------------------------- diffuse


@pytest.mark.parametrize("size", [(3, 4), (16, 32), (128, 256), (37, 50)])
def test_constant_environment_gives_pi_L_for_every_normal(size):
    rng = np.random.default_rng(1)
    image = np.broadcast_to(L_CONST, size + (3,))
    n = unit(rng, 500)
    e = ibl.irradiance(ibl.irradiance_sh(image), n)
    # Gauss nodes on the bilinear cells: 1e-9 or better (float32's ε is 6e-8)
    np.testing.assert_allclose(e, np.broadcast_to(math.pi * L_CONST.astype(float), e.shape), rtol=1e-8)
    _, _, _, w = ibl.sphere_quadrature(*size)
    assert abs(w.sum() / (4 * math.pi) - 1) < 1e-9


def test_quadrature_samples_are_the_lookup_interpolant():
    rng = np.random.default_rng(2)
    image = rng.uniform(0, 5, (9, 14, 3)).astype(np.float32)
    _, _, d, _, values = ibl.samples(image)
    np.testing.assert_allclose(values, lookup(image, d), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("size", [(2, 3), (9, 14), (64, 128), (100, 300)])
def test_probe_moments_are_the_numpy_projection_and_downsample(size):
    """build_probe's one-pass kernel (ibl._moments) against the definitions it fuses:
    project_sh / irradiance_sh and downsample, up to the order of the sums."""
    image = np.random.default_rng(size[1]).uniform(0, 5, size + (3,)).astype(np.float32)
    h, w = min(ibl.DOWNSAMPLE_SIZE[0], size[0]), min(ibl.DOWNSAMPLE_SIZE[1], size[1])
    l_lm, small, area = ibl._moments(image, h, w)
    np.testing.assert_allclose(l_lm, ibl.project_sh(image), rtol=1e-12, atol=1e-12)
    ref_small, ref_area = ibl.downsample(image)
    np.testing.assert_allclose(small, ref_small, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(area, ref_area, rtol=1e-12, atol=1e-15)
    probe = ibl.build_probe(image, [20.0])
    np.testing.assert_allclose(probe.irradiance, ibl.irradiance_sh(image), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(probe.maps[0], ibl.prefilter(ref_small, ref_area, ibl.blinn_to_phong(20.0)),
                               rtol=1e-6)


def test_irradiance_is_the_sh_basis_times_the_coefficients():
    rng = np.random.default_rng(11)
    e_lm, n = rng.normal(size=(9, 3)), unit(rng, 2000)
    np.testing.assert_allclose(ibl.irradiance(e_lm, n), ibl.sh_basis(n) @ e_lm, rtol=1e-12, atol=1e-12)
    grid = n[:1000].reshape(10, 100, 3)  # any leading shape
    np.testing.assert_allclose(ibl.irradiance(e_lm, grid), ibl.sh_basis(grid) @ e_lm, rtol=1e-12, atol=1e-12)


def test_band_limited_environments_match_funk_hecke():
    # L = 1 + a·ω and L = (a·ω)² have no SH content above l = 2: E(n) is exact,
    # π + (2π/3)·a·n and π/3 + (π/4)·(2/3)·P2(a·n) (only the bilinear texels differ).
    rng = np.random.default_rng(3)
    a = np.array([0.3, 0.5, -0.8]) / np.linalg.norm([0.3, 0.5, -0.8])
    n = unit(rng, 200)
    c = n @ a
    e_lin = ibl.irradiance(ibl.irradiance_sh(env_of(lambda d: 1.0 + 0.5 * d @ a)), n)[:, 0]
    np.testing.assert_allclose(e_lin, math.pi + (2 * math.pi / 3) * 0.5 * c, atol=2e-3)
    e_quad = ibl.irradiance(ibl.irradiance_sh(env_of(lambda d: (d @ a) ** 2)), n)[:, 0]
    np.testing.assert_allclose(e_quad, math.pi / 3 + (math.pi / 6) * (3 * c**2 - 1) / 2, atol=2e-3)


def test_single_bright_texel_against_brute_force_within_sh9_error(fine_sphere):
    # A (nearly) point source of power Φ: SH9 gives Φ·(1/4 + c/2 + 5/16·P2(c)), whose
    # error against Φ·max(0, c) is at most 0.09375·Φ (at the horizon).
    image = np.zeros((32, 64, 3), np.float32)
    image[9, 21] = 1000.0
    rng = np.random.default_rng(4)
    n = unit(rng, 150)
    e = ibl.irradiance(ibl.irradiance_sh(image), n)[:, 0]
    brute = brute_irradiance(image, n, fine_sphere)[:, 0]
    power = float((lookup(image, fine_sphere[0])[:, 0] * fine_sphere[1]).sum())
    c = n @ texel_directions(32, 64)[9, 21]
    predicted = power * (0.25 + c / 2 + 5 / 16 * (3 * c**2 - 1) / 2)
    np.testing.assert_allclose(e, predicted, atol=0.01 * power)
    assert np.abs(e - brute).max() <= 0.095 * power
    assert np.abs(e - brute).max() >= 0.05 * power  # the SH9 error is really there


def test_cosine_lobe_environment_against_brute_force_within_sh9_error(fine_sphere):
    # L = max(0, a·ω): SH9 misses only its l ≥ 4 part, at most 0.0164 in E (unit L).
    a = np.array([-0.6, 0.2, 0.7]) / np.linalg.norm([-0.6, 0.2, 0.7])
    image = env_of(lambda d: np.maximum(d @ a, 0.0))
    rng = np.random.default_rng(5)
    n = unit(rng, 150)
    e = ibl.irradiance(ibl.irradiance_sh(image), n)[:, 0]
    brute = brute_irradiance(image, n, fine_sphere)[:, 0]
    assert np.abs(e - brute).max() <= 0.0164 + 2e-3
    c = n @ a
    np.testing.assert_allclose(e, math.pi / 4 + math.pi / 3 * c + 5 * math.pi / 64 * (3 * c**2 - 1) / 2,
                               atol=2e-3)


# ----------------------------------------------------------------------------- specular


@pytest.mark.parametrize("phong", [0.5, 8.0, 50.0])
def test_prefilter_of_a_constant_environment_returns_it(phong):
    small, area = ibl.downsample(np.broadcast_to(L_CONST, (128, 256, 3)))
    np.testing.assert_allclose(small, np.broadcast_to(L_CONST, small.shape), rtol=1e-12)
    assert abs(area.sum() / (4 * math.pi) - 1) < 1e-9
    out = ibl.prefilter(small, area, phong)
    np.testing.assert_allclose(out, np.broadcast_to(L_CONST, out.shape), rtol=1e-6)


@pytest.mark.parametrize("phong", [2.0, 8.0, 30.0])
def test_prefilter_of_a_linear_environment_matches_funk_hecke(phong):
    # ∫ max(0, R·ω)^e' (1 + a·ω) dω / ∫ max(0, R·ω)^e' dω = 1 + (e'+1)/(e'+2)·a·R.
    a = np.array([0.3, 0.5, -0.8]) / np.linalg.norm([0.3, 0.5, -0.8])
    small, area = ibl.downsample(env_of(lambda d: 1.0 + 0.5 * d @ a, 128, 256))
    out = ibl.prefilter(small, area, phong)[..., 0]
    r = texel_directions(*out.shape)
    np.testing.assert_allclose(out, 1.0 + 0.5 * (phong + 1) / (phong + 2) * (r @ a), atol=2e-3)


def brute_specular(exponent, theta_v, n_t=2000, n_p=1000):
    """∫ (e+8)/(8π)·max(0, n·h)^e·max(0, n·ω) dω over the hemisphere (n = z)."""
    th = (np.arange(n_t) + 0.5) / n_t * (math.pi / 2)
    ph = (np.arange(n_p) + 0.5) / n_p * 2 * math.pi
    st, ct = np.sin(th)[:, None], np.cos(th)[:, None]
    w = np.stack(np.broadcast_arrays(st * np.cos(ph), st * np.sin(ph), ct), axis=-1)
    h = w + np.array([math.sin(theta_v), 0.0, math.cos(theta_v)])
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    f = (exponent + 8) / (8 * math.pi) * np.maximum(h[..., 2], 0.0) ** exponent * ct
    return float((f * st).sum() * (math.pi / 2 / n_t) * (2 * math.pi / n_p))


@pytest.mark.parametrize("exponent", [8.0, 32.0, 200.0])
def test_specular_of_a_constant_environment_is_the_brdf_integral(exponent):
    # Directional-albedo scaling: ks·A_e(n·v)·L, within 0.3 % of the lobe's integral
    # (measured ≤ 0.16 %: table interpolation and both quadratures).
    probe = ibl.build_probe(np.broadcast_to(L_CONST, (32, 64, 3)), [exponent])
    rng = np.random.default_rng(6)
    n = unit(rng, 1)
    t1 = np.cross(n[0], [0.3, 0.8, 0.1])
    t1 /= np.linalg.norm(t1)
    ks = np.array([[0.6, 0.3, 0.1]])
    for degrees in (0.0, 45.0, 75.0):
        t = math.radians(degrees)
        eye = 3.0 * (math.cos(t) * n[0] + math.sin(t) * t1)
        got = ibl.radiance(probe, np.zeros((1, 3)), n, eye, np.array([0]), np.zeros((1, 3)), ks,
                           np.array([exponent]))[0]
        np.testing.assert_allclose(got, ks[0] * L_CONST * brute_specular(exponent, t), rtol=3e-3)


def test_specular_looks_up_the_prefiltered_map_along_R():
    # L = 1 + 0.5·a·ω: the specular term is ks·A_e(n·v)·(1 + 0.5·(e'+1)/(e'+2)·a·R),
    # R = 2(n·v)n − v and e' = e/4 (the prefiltered map of a linear environment).
    a = np.array([0.3, 0.5, -0.8]) / np.linalg.norm([0.3, 0.5, -0.8])
    e, phong = 40.0, 10.0
    probe = ibl.build_probe(env_of(lambda d: 1.0 + 0.5 * d @ a, 128, 256), [e])
    flat = ibl.build_probe(np.ones((16, 32, 3), np.float32), [e])
    rng = np.random.default_rng(8)
    n = unit(rng, 200)
    pos = np.zeros((200, 3))
    eye = 5.0 * unit(rng, 1)[0]
    args = (pos, n, eye, np.zeros(200, int), np.zeros((1, 3)), np.ones((1, 3)), np.array([e]))
    got, albedo = ibl.radiance(probe, *args)[:, 0], ibl.radiance(flat, *args)[:, 0]
    v = eye / np.linalg.norm(eye)
    mu = n @ v
    r = 2 * mu[:, None] * n - v
    front = mu > 0.05
    expected = albedo * (1 + 0.5 * (phong + 1) / (phong + 2) * (r @ a))
    np.testing.assert_allclose(got[front], expected[front], rtol=3e-3)
    assert front.sum() > 50 and (got[mu <= 0] == 0).all()


def test_diffuse_radiance_is_albedo_L_and_one_sided():
    probe = ibl.build_probe(np.broadcast_to(L_CONST, (16, 32, 3)), [])
    rng = np.random.default_rng(7)
    n = unit(rng, 400)
    pos = rng.normal(size=(400, 3))
    eye = np.array([10.0, 1.0, 2.0])
    albedo = np.array([[0.7, 0.2, 0.4]])
    out = ibl.radiance(probe, pos, n, eye, np.zeros(400, int), albedo, np.zeros((1, 3)), np.ones(1))
    front = np.einsum("kc,kc->k", n, eye - pos) > 0
    np.testing.assert_allclose(out[front], np.broadcast_to(albedo[0] * L_CONST, out[front].shape), rtol=1e-6)
    assert front.sum() > 100 and (out[~front] == 0).all()


# ----------------------------------------------------------------------------- in the passes

CONSTANT = """
name = "ibl_constant"
purpose = "test"
[camera]
origin = [0.0, 1.2, 4.5]
target = [0.0, 0.0, 0.0]
fov_y = 45
near = 0.1
far = 100
width = 48
height = 48
[materials.white]
albedo = [0.5, 0.4, 0.3]
[materials.chrome]
albedo = [0.0, 0.0, 0.0]
mirror = [0.8, 0.8, 0.8]
[environment]
type = "checker"
width = 32
height = 16
color_a = [0.75, 0.5, 2.0]
color_b = [0.75, 0.5, 2.0]
[[objects]]
name = "ball"
shape = "icosphere"
material = "white"
radius = 0.6
subdivisions = 3
translate = [0.7, 0.0, 0.0]
[[objects]]
name = "mirror_ball"
shape = "icosphere"
material = "chrome"
radius = 0.6
subdivisions = 3
translate = [-0.8, 0.0, 0.0]
[[objects]]
name = "floor"
shape = "plane"
material = "chrome"
size = [6.0, 6.0]
translate = [0.0, -0.6, 0.0]
"""


@pytest.fixture(scope="module")
def constant_scene(tmp_path_factory):
    path = tmp_path_factory.mktemp("ibl") / "ibl_constant.toml"
    path.write_text(CONSTANT)
    return scenes.load(path)


@pytest.mark.parametrize("technique", sorted(registry()))
def test_every_technique_lights_diffuse_surfaces_by_the_environment(technique, constant_scene):
    # Constant environment L: the diffuse ball is albedo·L everywhere it is seen.
    frame = render(constant_scene, technique)
    expected = np.array([0.5, 0.4, 0.3]) * L_CONST
    ball = frame.object_id == 0
    assert ball.sum() > 50
    np.testing.assert_allclose(frame.color[ball], np.broadcast_to(expected, frame.color[ball].shape), rtol=1e-5)
    entry = [p for p in frame.passes if p["name"] == "ibl"]
    assert entry == [{"name": "ibl", "status": "ran", "reason": ibl.REASON}]


@pytest.mark.parametrize("technique, params, count", [("mirror", {}, 100),
                                                      ("cubemap", {"source": "rendered", "resolution": 32}, 5)])
def test_reflected_worlds_are_lit_by_the_environment(technique, params, count, constant_scene):
    # The diffuse ball seen in a mirror (planar recursion, or the rendered cube map's
    # forward renders) is albedo·L too, not black.
    frame = render(constant_scene, technique, params)
    expected = np.array([0.5, 0.4, 0.3]) * L_CONST
    seen = np.all(np.abs(frame.reflected - expected) < 1e-4 * L_CONST.max(), axis=-1)
    assert seen.sum() >= count


def test_ibl_is_logged_skipped_without_environment_and_reused_with_a_memo(constant_scene):
    bare = dataclasses.replace(constant_scene, environment=None)
    entry = [p for p in render(bare, "forward").passes if p["name"] == "ibl"]
    assert entry == [{"name": "ibl", "status": "skipped", "reason": "scene has no environment"}]
    memo = PassMemo(constant_scene)
    render(constant_scene, "forward", {}, "phong", memo)
    again = [p for p in render(constant_scene, "equirect", {}, "flat", memo).passes if p["name"] == "ibl"]
    assert len(again) == 1 and again[0]["status"] == "reused"


@pytest.mark.parametrize("shading", ["flat", "gouraud", "phong"])
def test_shading_modes_evaluate_ibl_per_face_vertex_or_fragment(shading):
    scene = scenes.load("env_mirrors", 48, 48)
    glossy = Material("glossy", (0.5, 0.2, 0.1), (0.4, 0.4, 0.4), 20.0)
    scene = dataclasses.replace(scene, materials={"chrome": glossy})
    log = PassLog()
    v = prepare(scene, log)
    _, vis = camera_pass(v, log)
    s = surface(v, vis, shading, log)
    g = v.geo
    at = lambda p, n, m: ibl.radiance(v.probe, p, n, v.eye, m, g.albedo, g.specular, g.exponent)  # noqa: E731
    if shading == "phong":
        expected = at(s.position, s.normal, s.object)
    elif shading == "gouraud":
        expected = s.frags.interpolate(g.triangles, at(g.positions, g.normals, g.vertex_object))
    else:
        expected = s.frags.per_triangle(at(g.positions[g.triangles].mean(axis=1), g.face_normals, g.tri_object))
    np.testing.assert_allclose(s.ambient, expected, rtol=1e-6, atol=1e-7)
    assert s.ambient.max() > 0.1


def test_ibl_is_not_shadowed():
    # Under the sky and a point light, the shadow volume's shadowed floor is exactly
    # the environment's light on it: what `forward` gives without the light.
    scene = scenes.load("box_on_plane", 64, 64)
    sky = scenes.load("env_mirrors", 8, 8).environment
    scene = dataclasses.replace(scene, environment=sky)
    shadowed = render(scene, "shadow_volume")
    unlit = render(dataclasses.replace(scene, lights=()), "forward")
    dark = (shadowed.shadow[0] == 0) & (shadowed.object_id >= 0)
    assert dark.sum() > 50
    np.testing.assert_allclose(shadowed.color[dark], unlit.color[dark], rtol=1e-6)
    assert unlit.color[dark].min() > 0.01
