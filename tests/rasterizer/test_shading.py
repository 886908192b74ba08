"""Illumination units and the three shading modes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rasterizer import render
from rasterizer.geometry import camera_rays
from rasterizer.shading import build_emitters, direct_radiance
from scenes import shapes
from scenes.model import (
    Camera, DirectionalLight, Material, Object, PointLight, RectLight, Scene, SphereLight, SpotLight,
)


def make_object(name, mesh, material, translate=(0, 0, 0), rotate=(0, 0, 0)):
    m = shapes.compose_transform(translate, rotate, (1, 1, 1))
    return Object(name, "mesh", {}, m, material, shapes.transform_mesh(mesh, m))


def plane_scene(light, size=64, albedo=(0.7, 0.5, 0.3)):
    cam = Camera((0.4, 3.0, 2.5), (0.0, 0.0, 0.0), (0, 1, 0), 60.0, 0.1, 50.0, size, size)
    mats = {"floor": Material("floor", albedo)}
    return Scene("plane", "test", (), cam, (light,), mats,
                 (make_object("floor", shapes.plane((20.0, 20.0), 4), "floor"),))


def floor_hits(scene):
    """Exact ray–plane (y = 0) hits at the pixel centres: (H, W, 3) float64."""
    eye = np.asarray(scene.camera.origin, float)
    d = camera_rays(scene.camera)
    t = -eye[1] / d[..., 1]
    return eye + t[..., None] * d


def test_diffuse_plane_under_point_light_matches_closed_form():
    light = PointLight((1.0, 2.0, -0.5), (30.0, 20.0, 10.0))
    scene = plane_scene(light)
    frame = render(scene, "forward", shading="phong")
    p = floor_hits(scene)
    to_light = np.asarray(light.position) - p
    r2 = (to_light**2).sum(-1)
    cos = to_light[..., 1] / np.sqrt(r2)
    expected = np.asarray(light.intensity) * np.asarray((0.7, 0.5, 0.3)) * (cos / (math.pi * r2))[..., None]
    covered = frame.object_id == 0
    assert covered.mean() > 0.9
    np.testing.assert_allclose(frame.color[covered], expected[covered], rtol=1e-5)


def test_directional_light_irradiance_is_cosine_weighted():
    light = DirectionalLight((0.6, -0.8, 0.0), (2.0, 2.0, 2.0))
    frame = render(plane_scene(light, albedo=(0.5, 0.5, 0.5)), "forward")
    covered = frame.object_id == 0
    expected = 2.0 * 0.8 * 0.5 / math.pi
    np.testing.assert_allclose(frame.color[covered], expected, rtol=1e-5)


def test_spot_falloff_is_mitsubas_linear_in_angle():
    # Mitsuba's spot: 1 inside beam_width, (cutoff − θ)/(cutoff − beam) up to cutoff, 0 beyond.
    spot = SpotLight((0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (1.0, 1.0, 1.0), 30.0, 10.0)
    em = build_emitters([spot])
    angles = np.radians([0.0, 5.0, 10.0, 15.0, 20.0, 29.0, 31.0])
    # Points on a sphere of radius 1 around the light, normals facing it.
    dirs = np.stack([np.sin(angles), -np.cos(angles), np.zeros_like(angles)], axis=1)
    pos = np.asarray(spot.position) + dirs
    out = direct_radiance(pos, -dirs, np.asarray(spot.position), np.zeros(7, np.int32),
                          np.full((1, 3), math.pi), np.zeros((1, 3)), np.ones(1), em)[:, 0, 0]
    theta = np.degrees(angles)
    expected = np.clip((30.0 - theta) / 20.0, 0.0, 1.0)
    np.testing.assert_allclose(out, expected, atol=1e-6)


def test_sphere_light_is_a_point_light_of_intensity_l_pi_r2():
    sphere = SphereLight((0.0, 2.0, 0.0), 0.25, (5.0, 5.0, 5.0))
    point = PointLight((0.0, 2.0, 0.0), tuple(5.0 * math.pi * 0.25**2 for _ in range(3)))
    pos = np.array([[0.3, 0.0, 0.2], [1.0, 0.0, -1.0]])
    nrm = np.array([[0.0, 1.0, 0.0]] * 2)
    args = (pos, nrm, np.array([0.0, 5.0, 0.0]), np.zeros(2, np.int32), np.full((1, 3), 0.5), np.zeros((1, 3)), np.ones(1))
    np.testing.assert_allclose(direct_radiance(*args, build_emitters([sphere])),
                               direct_radiance(*args, build_emitters([point])), rtol=1e-6)


def test_rect_light_samples_converge_to_the_form_factor():
    # Irradiance at the centre below a square light: E = L·∫ cosθ cosθ' / r² dA (closed
    # form for a square of side 2a at height h directly above: Lambert's formula).
    a, h, radiance = 0.5, 1.0, 3.0
    light = RectLight((0.0, h, 0.0), (2 * a, 0.0, 0.0), (0.0, 0.0, 2 * a), (radiance,) * 3)
    assert light.normal[1] < 0  # emits downwards
    pos = np.zeros((1, 3))
    nrm = np.array([[0.0, 1.0, 0.0]])
    x = a / math.sqrt(a * a + h * h)
    exact_e = radiance * 4 * x * math.atan(x)  # E = 4·L·(a/√(a²+h²))·atan(a/√(a²+h²))
    errors = []
    for n in (4, 64, 1024):
        e = direct_radiance(pos, nrm, np.array([0.0, 3.0, 0.0]), np.zeros(1, np.int32), np.full((1, 3), math.pi),
                            np.zeros((1, 3)), np.ones(1), build_emitters([light], n))[0, 0, 0]
        errors.append(abs(e - exact_e) / exact_e)
    assert errors[-1] < 1e-3 and errors[0] > errors[-1]


def sphere_scene(shading_size=96):
    cam = Camera((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), (0, 1, 0), 40.0, 0.1, 20.0, shading_size, shading_size)
    mats = {"shiny": Material("shiny", (0.3, 0.3, 0.3), (0.6, 0.6, 0.6), 60.0)}
    light = PointLight((2.0, 2.0, 4.0), (40.0, 40.0, 40.0))
    coarse = shapes.sphere(1.0, 6, 8)
    return Scene("sphere", "test", (), cam, (light,), mats, (make_object("ball", coarse, "shiny"),))


@pytest.fixture(scope="module")
def modes():
    scene = sphere_scene()
    return {m: render(scene, "forward", shading=m) for m in ("flat", "gouraud", "phong")}


def test_flat_shading_is_constant_per_triangle(modes):
    flat = modes["flat"].color
    phong = modes["phong"].color
    # Pixels of equal flat colour form facets: far fewer distinct values than pixels,
    # while Phong shading varies smoothly across every facet.
    covered = modes["flat"].object_id == 0
    n_flat = len(np.unique(flat[covered].round(6), axis=0))
    n_phong = len(np.unique(phong[covered].round(6), axis=0))
    assert n_flat <= 6 * 8 and n_phong > 20 * n_flat


def test_gouraud_misses_the_highlight_that_phong_shows(modes):
    covered = modes["phong"].object_id == 0
    lum = {m: f.color[..., 1] for m, f in modes.items()}
    peak = np.unravel_index(np.argmax(np.where(covered, lum["phong"], 0)), lum["phong"].shape)
    # On a coarse sphere the highlight falls inside a facet: Phong shading puts the peak
    # there, Gouraud only interpolates the dimmer vertex colours.
    assert lum["phong"][peak] > 1.5 * lum["gouraud"][peak]
    assert lum["phong"][covered].max() > 1.3 * lum["gouraud"][covered].max()
    # The modes change shading only, never which pixels the sphere covers.
    for m in ("flat", "gouraud"):
        np.testing.assert_array_equal(modes[m].object_id, modes["phong"].object_id)


def test_back_of_a_one_sided_surface_is_black():
    light = PointLight((0.0, -2.0, 0.0), (10.0, 10.0, 10.0))  # below the floor
    frame = render(plane_scene(light), "forward")
    covered = frame.object_id == 0
    assert covered.any() and np.all(frame.color[covered] == 0.0)


def test_unlit_fragments_get_zero_direct_light_whatever_the_memory_held():
    """The shading kernels write every value of their (K, L, 3) outputs (no memset
    beforehand): fragments no light reaches — seen from below, or facing away from the
    light — come out exactly 0, also where the allocator hands back memory full of ones."""
    from rasterizer.shading import surface_terms

    k = 4096
    rng = np.random.default_rng(4)
    pos = rng.normal(size=(k, 3))
    nrm = np.tile([0.0, 1.0, 0.0], (k, 1))
    lights = build_emitters([DirectionalLight((0.0, 1.0, 0.0), (1.0, 1.0, 1.0)), PointLight((0, -9, 0), (5, 5, 5))])
    eye = np.array([0.0, 50.0, 0.0])  # above every fragment; both lights shine from below
    tables = (np.zeros(k, np.int32), np.full((1, 3), 0.5), np.full((1, 3), 0.2), np.full(1, 10.0))
    for _ in range(3):
        np.ones((k, 2, 3), np.float32).sum()  # freed memory full of ones for the next allocation
        np.testing.assert_array_equal(direct_radiance(pos, nrm, eye, *tables, lights), 0.0)
        np.ones((k, 2, 3), np.float32).sum()
        _, _, direct = surface_terms(np.zeros(k, np.int32), pos, nrm, eye, tables[0], np.zeros((1, 3)), (0, 0, 0),
                                     *tables[1:], np.zeros((1, 3)), lights)
        np.testing.assert_array_equal(direct, 0.0)
    lit = direct_radiance(pos, -nrm, -eye, *tables, lights)  # the same fragments seen and lit from below
    assert (lit[:, 0] > 0).all() and (lit[:, 1] > 0).all()
