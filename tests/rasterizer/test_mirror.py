"""`mirror`: stencil planar mirrors with recursion (64–128² images).

"inside" is the library two_mirrors scene with the camera moved between the mirrors, so
that mirrors seen in mirrors are visible (from the library camera the right mirror is
not visible in the left one). The reference comparisons also drop the floor: the
rasterizer draws no shadows and no diffuse interreflection, which the path tracer does
(the floor's shadows and the floor-lit underside of the ball would swamp the mirror
error)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import scenes
from rasterizer import render, transforms
from pixel_centres import pixel_rays
from rasterizer.techniques import mirror

SIZE = 128


def inside(size=SIZE, floor=True):
    sc = scenes.load("two_mirrors", size, size)
    cam = dataclasses.replace(sc.camera, origin=(1.6, 1.4, 1.2), target=(-2.0, 0.9, -0.3))
    objects = sc.objects if floor else tuple(o for o in sc.objects if o.name != "floor")
    return dataclasses.replace(sc, camera=cam, objects=objects)


def mirror_ids(scene):
    return [i for i, _ in mirror.planar_mirrors(scene)]


def ball_pixels(frame, scene):
    """Pixels whose reflected radiance is the red ball's colour."""
    r = frame.reflected
    return (r[..., 0] > 2 * r[..., 1]) & (r[..., 0] > 0.01)


# ----------------------------------------------------------------------------- no Mitsuba


def test_reflected_worlds_use_the_reflection_matrix(monkeypatch):
    scene = inside(64)
    calls = []
    real = transforms.reflection

    def spy(plane):
        calls.append(np.asarray(plane, float))
        return real(plane)

    monkeypatch.setattr(mirror.transforms, "reflection", spy)
    mirror.render_levels(scene, {"depth": 2})
    planes = {tuple(np.round(p, 9)) for _, p in mirror.planar_mirrors(scene)}
    assert calls and {tuple(np.round(p, 9)) for p in calls} == planes
    # The left mirror is the plane x = −2 (normal +x): reflection x → −4 − x.
    left = [p for p in calls if p[0] > 0.5][0]
    expected = np.diag([-1.0, 1.0, 1.0, 1.0])
    expected[0, 3] = -4.0
    np.testing.assert_allclose(real(left), expected, atol=1e-12)


def test_facing_mirrors_at_depth_3_show_three_nested_reflections():
    scene = inside()
    frame, levels, draws = mirror.render_levels(scene, {"depth": 3})
    assert set(np.unique(levels)) == {0, 1, 2, 3}
    ball = ball_pixels(frame, scene)
    per_level = [int((ball & (levels == k)).sum()) for k in (1, 2, 3)]
    assert all(n > 10 for n in per_level), per_level  # a ball copy at every level
    assert per_level[0] > per_level[1] > per_level[2]  # nested copies shrink
    # The levels alternate between the two mirrors (left, right, left).
    left, right = mirror_ids(scene)
    assert [(k, o) for k, o, n in draws] == [(1, left), (2, right), (3, left)]
    # Depth 2 stops at level 2: no third copy.
    _, levels2, _ = mirror.render_levels(scene, {"depth": 2})
    assert levels2.max() == 2


@pytest.mark.parametrize("depth", [1, 3])
def test_no_nan_and_no_reflection_outside_the_mirrors(depth):
    scene = inside()
    frame, levels, _ = mirror.render_levels(scene, {"depth": depth})
    plain = render(scene, "forward", {})
    assert np.isfinite(frame.color).all() and np.isfinite(frame.reflected).all()
    on_mirror = np.isin(frame.object_id, mirror_ids(scene))
    # Pixels not covered by a mirror are exactly the forward render.
    np.testing.assert_array_equal(frame.color[~on_mirror], plain.color[~on_mirror])
    np.testing.assert_array_equal(frame.depth, plain.depth)
    assert not frame.reflected[~on_mirror].any()
    # The stencil levels stay inside the mirrors; reflected light arrives only there
    # (the sky, with no environment, reflects black).
    assert not levels[~on_mirror].any() and levels.max() == depth
    lit_mirror = frame.reflected.sum(axis=-1) > 0
    assert not lit_mirror[levels == 0].any() and lit_mirror.sum() > 1000
    assert (frame.shadow == 1).all()
    assert any(p["name"] == "shadow" and p["status"] == "skipped" for p in frame.passes)


def test_mirror_seen_from_behind_draws_nothing():
    sc = scenes.load("two_mirrors", 64, 64)
    cam = dataclasses.replace(sc.camera, origin=(-3.5, 1.3, 0.5), target=(2.0, 1.2, 0.0))
    scene = dataclasses.replace(sc, camera=cam)
    frame, levels, draws = mirror.render_levels(scene, {"depth": 3})
    plain = render(scene, "forward", {})
    left = scene.objects[mirror_ids(scene)[0]].name
    assert np.isin(frame.object_id, mirror_ids(scene)[:1]).sum() > 100  # its back is in view
    skipped = [p["reason"] for p in frame.passes if p["name"] == "mirror" and p["status"] == "skipped"]
    assert any(r.startswith(f"{left} at level 1: its plane faces away") for r in skipped), skipped
    assert draws == [] and levels.max() == 0
    np.testing.assert_array_equal(frame.color, plain.color)
    assert not frame.reflected.any()



# A hall of mirrors with a closed-form answer: two facing vertical mirrors x = ±HALL_X
# (reflectance RHO, albedo 0), a Lambertian floor (albedo HALL_ALBEDO) under a directional
# light straight down (irradiance HALL_E): every floor point has the same radiance
# L = albedo·E/π towards every eye, and nothing else is in the scene.
HALL_X, HALL_HEIGHT, HALL_LENGTH = 2.0, 6.0, 40.0
RHO, HALL_ALBEDO, HALL_E = 0.9, 0.7, 3.0


def hall(size=96):
    from scenes import shapes
    from scenes.model import Camera, DirectionalLight, Material, Object, Scene

    def place(name, mesh, material, translate=(0.0, 0.0, 0.0), rotate=(0.0, 0.0, 0.0)):
        m = shapes.compose_transform(translate, rotate, (1, 1, 1))
        return Object(name, "mesh", {}, m, material, shapes.transform_mesh(mesh, m))

    cam = Camera((1.0, 4.0, 0.0), (-2.0, 3.2, 0.3), (0, 1, 0), 40.0, 0.1, 100.0, size, size)
    materials = {"floor": Material("floor", albedo=(HALL_ALBEDO,) * 3),
                 "mirror": Material("mirror", albedo=(0.0,) * 3, mirror=(RHO,) * 3)}
    objects = (place("floor", shapes.plane((2 * HALL_X + 4, HALL_LENGTH)), "floor"),
               place("left", shapes.plane((HALL_HEIGHT, HALL_LENGTH)), "mirror", (-HALL_X, HALL_HEIGHT / 2, 0), (0, 0, -90)),
               place("right", shapes.plane((HALL_HEIGHT, HALL_LENGTH)), "mirror", (HALL_X, HALL_HEIGHT / 2, 0), (0, 0, 90)))
    return Scene("hall", "test", (), cam, (DirectionalLight((0.0, -1.0, 0.0), (HALL_E,) * 3),), materials, objects)


def hall_truth(cam):
    """Closed form per pixel centre: (on the left mirror (H, W) bool, reflections before
    the floor k (H, W) int, 0 where the ray never reaches the floor). The mirrors unfold
    the ray into a straight line: travelling |d_x| per unit length towards −x from o_x it
    meets a mirror after o_x + X, then every 2X, and reaches the floor at t = o_y/(−d_y)."""
    eye, d = pixel_rays(cam)
    assert (d[..., 0] < 0).all()  # every ray heads for the left mirror
    first = (eye[0] + HALL_X) / -d[..., 0]  # ray length to the left mirror's plane
    down = d[..., 1] < 0
    floor_t = np.where(down, eye[1] / np.where(down, -d[..., 1], 1.0), np.inf)
    on_left = (first < floor_t) & (eye[1] + first * d[..., 1] < HALL_HEIGHT)
    travel = np.where(down, floor_t * -d[..., 0], 0.0)  # x distance to the floor, unfolded
    k = np.where(down & on_left, np.floor((travel - (eye[0] + HALL_X)) / (2 * HALL_X)) + 1, 0).astype(int)
    return on_left, k


def test_reflection_at_depth_d_is_within_the_geometric_tail_of_the_infinite_recursion():
    """An absolute ceiling beside the ordering test against the path tracer. In the hall
    the reflected radiance at a left-mirror pixel whose ray meets k mirrors before the
    floor is, with infinite recursion, I∞ = ρ^(k−1)·L (0 for a ray that never reaches the
    floor: no environment); at depth d the recursion stops after d levels, so exactly
    I_d = I∞ for k ≤ d and 0 beyond, and |I_d − I∞| ≤ ρ^d·L — the geometric tail — with
    equality where k = d + 1. Checked on every mirror pixel whose 8 neighbours have the
    same k (where a level boundary crosses a pixel, the rasterized edge may fall either
    side)."""
    scene = hall()
    on_left, k = hall_truth(scene.camera)
    left = [i for i, o in enumerate(scene.objects) if o.name == "left"][0]
    radiance = HALL_ALBEDO * HALL_E / np.pi
    core = on_left.copy()
    hh, ww = k.shape
    pad = np.pad(k, 1, mode="edge")
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            core &= pad[1 + di:1 + di + hh, 1 + dj:1 + dj + ww] == k
    assert all(((k == j) & core).sum() > 20 for j in range(1, 6))  # levels 1 … 5 seen, away from their edges
    assert ((k == 0) & core).sum() > 20  # and rays that never reach the floor
    infinite = np.where(k > 0, RHO ** (np.maximum(k, 1) - 1.0) * radiance, 0.0)
    for depth in (1, 2, 3, 4):
        frame = render(scene, "mirror", {"depth": depth})
        np.testing.assert_array_equal(frame.object_id[core] == left, True)
        got = frame.reflected[core].astype(np.float64)  # (n, 3): grey, every channel alike
        want = np.where((k[core] >= 1) & (k[core] <= depth), infinite[core], 0.0)
        np.testing.assert_allclose(got, np.repeat(want[:, None], 3, axis=1), rtol=1e-5, atol=1e-6 * radiance)
        tail = np.abs(got - infinite[core][:, None]).max()
        assert tail <= RHO ** depth * radiance * (1 + 1e-5)
        assert tail >= RHO ** depth * radiance * (1 - 1e-5)


def test_depth_parameter_is_checked():
    from rasterizer.techniques import TechniqueError, get

    with pytest.raises(TechniqueError):
        get("mirror").resolve({"depth": 0})
    assert get("mirror").resolve({})["depth"] == 2


# ----------------------------------------------------------------------------- Mitsuba


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.mark.mitsuba
def test_error_falls_with_depth_against_the_path_traced_reference(mi, tmp_path):
    from harness import metrics
    from harness.cache import ReferenceCache
    from harness.reference import ReferenceSettings, reference

    scene = inside(64, floor=False)
    cache = ReferenceCache(tmp_path / "cache")
    deep = reference(mi, scene, ReferenceSettings(spp=64, seeds=2, mirror_recursion=6), cache)
    errors, matched = [], []
    for depth in (1, 2, 3, 4):
        frame = render(scene, "mirror", {"depth": depth})
        on_mirror = np.isin(frame.object_id, mirror_ids(scene))
        errors.append(metrics.relmse(frame.color, deep.mean, on_mirror).value)
        ref = reference(mi, scene, ReferenceSettings(spp=64, seeds=2, mirror_recursion=depth), cache)
        assert ref.meta["integrator"]["max_depth"] == depth + 2
        matched.append(metrics.relmse(frame.color, ref.mean, on_mirror).value)
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[0] > 2 * errors[3], errors
    # Against the reference of the same recursion the error is that of the scene's
    # other differences (pixel-area antialiasing, the ball's shadow on the cube), not
    # of the missing bounces: below the depth-1 error against the deep reference.
    assert max(matched) < 0.5 * errors[0], (matched, errors)
