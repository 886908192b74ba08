"""Matrices: GL conventions and the lecture's special cases."""
from __future__ import annotations

import numpy as np
import pytest

from rasterizer import transforms


def test_look_at_maps_target_to_minus_z_and_up_to_plus_y():
    view = transforms.look_at((1.0, 2.0, 3.0), (1.0, 2.0, -7.0), (0, 1, 0))
    np.testing.assert_allclose(view @ [1.0, 2.0, -7.0, 1.0], [0, 0, -10, 1], atol=1e-12)
    np.testing.assert_allclose(view @ [1.0, 3.0, 3.0, 1.0], [0, 1, 0, 1], atol=1e-12)
    np.testing.assert_allclose(view @ [2.0, 2.0, 3.0, 1.0], [1, 0, 0, 1], atol=1e-12)


def test_perspective_maps_near_and_far_to_the_depth_range():
    proj = transforms.perspective(90.0, 2.0, 0.5, 10.0)
    for z, ndc in ((-0.5, -1.0), (-10.0, 1.0)):
        clip = proj @ [0.0, 0.0, z, 1.0]
        assert clip[2] / clip[3] == pytest.approx(ndc)
    clip = proj @ [1.0, 1.0, -1.0, 1.0]  # 45° up and right at fov 90, aspect 2
    np.testing.assert_allclose(clip[:2] / clip[3], [0.5, 1.0])


def test_infinite_perspective_is_the_far_limit_and_keeps_points_at_infinity():
    finite = transforms.perspective(60.0, 1.5, 0.1, 1e12)
    infinite = transforms.perspective_infinite(60.0, 1.5, 0.1)
    np.testing.assert_allclose(finite, infinite, rtol=1e-9, atol=1e-9)
    clip = infinite @ [0.3, -0.2, -1.0, 0.0]  # a direction: a point at infinity
    assert clip[3] > 0 and clip[2] / clip[3] == pytest.approx(1.0)


def test_ortho_and_viewport():
    m = transforms.ortho(-2, 2, -1, 1, 1, 11)
    np.testing.assert_allclose(m @ [2, 1, -11, 1], [1, 1, 1, 1])
    np.testing.assert_allclose(m @ [-2, -1, -1, 1], [-1, -1, -1, 1])
    vp = transforms.viewport(0, 0, 640, 480)
    np.testing.assert_allclose(vp @ [-1, 1, -1, 1], [0, 0, 0, 1])  # NDC top-left → row 0
    np.testing.assert_allclose(vp @ [1, -1, 1, 1], [640, 480, 1, 1])


def test_normal_matrix_keeps_normals_perpendicular_under_non_uniform_scale():
    m = np.diag([2.0, 0.5, 3.0, 1.0])
    tangent = np.array([1.0, 1.0, 0.0])
    normal = np.array([1.0, -1.0, 0.0])
    t2 = m[:3, :3] @ tangent
    n2 = transforms.normal_matrix(m) @ normal
    assert abs(np.dot(t2, n2)) < 1e-12


def test_reflection_about_y0_is_the_lectures_diag_matrix():
    np.testing.assert_array_equal(transforms.reflection((0, 1, 0, 0)), np.diag([1.0, -1.0, 1.0, 1.0]))


def test_reflection_about_any_plane_is_an_involution_fixing_the_plane():
    rng = np.random.default_rng(3)
    plane = np.append(rng.normal(size=3), 0.7)
    r = transforms.reflection(plane * 3.0)  # any scale of the plane
    np.testing.assert_allclose(r @ r, np.eye(4), atol=1e-12)
    n = plane[:3] / np.linalg.norm(plane[:3])
    on_plane = np.append(-0.7 / np.linalg.norm(plane[:3]) * n + np.cross(n, [1, 0, 0]), 1.0)
    np.testing.assert_allclose(r @ on_plane, on_plane, atol=1e-12)
    assert abs(np.linalg.det(r[:3, :3]) + 1.0) < 1e-12


def test_planar_shadow_on_y0_is_the_lectures_matrix():
    lx, ly, lz = 1.5, 4.0, -0.5
    m = transforms.planar_shadow((0, 1, 0, 0), (lx, ly, lz, 1))
    lecture = np.array([[ly, -lx, 0, 0], [0, 0, 0, 0], [0, -lz, ly, 0], [0, -1, 0, ly]])
    np.testing.assert_allclose(m, lecture)


@pytest.mark.parametrize("light_w", [1.0, 0.0])
def test_planar_shadow_projects_onto_the_plane_along_the_light(light_w):
    rng = np.random.default_rng(5)
    plane = np.array([0.2, 1.0, -0.1, 0.3])
    light = np.array([0.5, 6.0, 1.0, light_w]) if light_w else np.array([0.3, 1.0, 0.2, 0.0])
    m = transforms.planar_shadow(plane, light)
    for _ in range(5):
        p = np.append(rng.uniform(-1, 1, 3) + [0, 2, 0], 1.0)
        s = m @ p
        s = s / s[3]
        assert abs(plane @ s) < 1e-12  # on the plane
        # s lies on the line through p and the light.
        d = light[:3] - p[:3] * light[3] if light_w else light[:3]
        np.testing.assert_allclose(np.cross(s[:3] - p[:3], d), 0, atol=1e-9)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_row_norms_are_numpys_norm_bit_for_bit(dtype):
    """The per-pixel direction set-ups normalise with row_norms: the same values as
    np.linalg.norm(v, axis=-1), so that their rays did not move."""
    rng = np.random.default_rng(21)
    v = (rng.normal(0, 1, (64, 48, 3)) * rng.uniform(1e-3, 1e3, (64, 48, 1))).astype(dtype)
    got = transforms.row_norms(v)
    assert got.dtype == dtype and got.shape == (64, 48)
    np.testing.assert_array_equal(got, np.linalg.norm(v, axis=-1))
    np.testing.assert_array_equal(transforms.row_norms(v.reshape(-1, 3), keepdims=True),
                                  np.linalg.norm(v.reshape(-1, 3), axis=1, keepdims=True))
