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
