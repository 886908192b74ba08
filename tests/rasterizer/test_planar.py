"""`planar`: Blinn's projected shadows with stencil and polygon offset, against the
exact ray-traced visibility oracle (128² images)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import scenes
from rasterizer import render, transforms
from rasterizer.frame import PassLog
from rasterizer.interpolate import Fragments
from rasterizer.lights import homogeneous_position
from rasterizer.passes import camera_pass, prepare
from rasterizer.state import PolygonOffset
from rasterizer.techniques import planar

SIZE = 128


def load(name):
    return scenes.load(name, SIZE, SIZE)


def passes_named(frame, name):
    return [p for p in frame.passes if p["name"] == name]


def camera_objects(v, vis):
    """(H·W,) object id seen at each pixel (−1 background)."""
    f = Fragments(vis)
    out = np.full(f.shape[0] * f.shape[1], -1)
    out[f.pixels] = v.geo.tri_object[f.tri]
    return out


# ----------------------------------------------------------------------------- no Mitsuba


@pytest.mark.parametrize("name", ["box_on_plane", "grazing_light"])
def test_projected_occluders_lie_on_the_receiver_plane_along_the_light(name):
    scene = load(name)
    g = prepare(scene, PassLog()).geo
    plane = scene.objects[0].mesh.plane()
    light_h, _ = homogeneous_position(scene.lights[0])
    tris = g.object_triangles(range(1, len(scene.objects)))
    pos, tris, m, planes = planar.shadow_geometry(g.positions, tris, plane, light_h, True)
    pos = pos[np.unique(tris)]
    # The technique's matrix is Blinn's (tested against the lecture's y = 0 matrix).
    np.testing.assert_array_equal(m, transforms.planar_shadow(plane, light_h))
    h = np.c_[pos, np.ones(len(pos))] @ m.T
    assert np.all(h[:, 3] > 0)  # every occluder vertex is below the light here
    s = h[:, :3] / h[:, 3:]
    np.testing.assert_allclose(s @ plane[:3] + plane[3], 0, atol=1e-9)
    towards = light_h[:3] - pos * light_h[3]  # p → light (or the direction to the sun)
    np.testing.assert_allclose(np.cross(s - pos, towards), 0, atol=1e-8)
    assert planes == (planar.W_POSITIVE,)


def test_clip_to_front_keeps_the_front_part_watertight():
    # A closed icosphere cut by a plane: the kept area + the cut-away area
    # is the whole area, and every new vertex lies on the plane.
    from scenes import shapes

    mesh = shapes.icosphere(1.0, 2)
    plane = np.array([0.3, 1.0, -0.2, 0.25])
    plane /= np.linalg.norm(plane[:3])

    def area(p, t):
        return 0.5 * np.linalg.norm(np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]), axis=1).sum()

    front_p, front_t = planar.clip_to_front(mesh.positions, mesh.triangles, plane)
    back_p, back_t = planar.clip_to_front(mesh.positions, mesh.triangles, -plane)
    assert area(front_p, front_t) + area(back_p, back_t) == pytest.approx(area(mesh.positions, mesh.triangles))
    d = front_p[np.unique(front_t)] @ plane[:3] + plane[3]
    assert d.min() >= -1e-12
    new = front_p[len(mesh.positions):]
    np.testing.assert_allclose(new @ plane[:3] + plane[3], 0, atol=1e-12)
    # Shared edges are cut at bit-identical points: each new point appears twice.
    _, counts = np.unique(new, axis=0, return_counts=True)
    assert np.all(counts == 2)
    # Winding is kept: the clipped faces still point outwards.
    c = front_p[front_t].mean(axis=1)
    n = np.cross(front_p[front_t[:, 1]] - front_p[front_t[:, 0]], front_p[front_t[:, 2]] - front_p[front_t[:, 0]])
    big = np.linalg.norm(n, axis=1) > 1e-9
    assert np.all(np.einsum("ij,ij->i", n[big], c[big]) > 0)


def test_stencil_marks_the_receivers_visible_pixels_and_darkens_them_once():
    scene = load("box_on_plane")
    v = prepare(scene, PassLog())
    fb, vis = camera_pass(v, PassLog())
    g = v.geo
    plane = scene.objects[0].mesh.plane()
    light_h, _ = homogeneous_position(scene.lights[0])
    # The box's triangles twice over: overlapping shadow triangles.
    tris = np.concatenate([g.object_triangles([1])] * 2)
    pos, tris, m, planes = planar.shadow_geometry(g.positions, tris, plane, light_h, True)
    shadowed = planar.stencil_shadow(fb, v.view_proj, g.positions, g.object_triangles([0]), pos, tris, m, planes,
                                     7, PolygonOffset(-1.0, -4.0))
    floor = camera_objects(v, vis) == 0
    marked = fb.stencil.reshape(-1) == 7
    assert shadowed.sum() > 100
    assert not np.any(shadowed & ~floor)  # never over the receiver's edge
    np.testing.assert_array_equal(marked | shadowed, floor)  # every floor pixel, once
    assert set(np.unique(fb.stencil)) <= {0, 7}
    # The offset lifts towards the eye: pushed away instead, every shadow fragment fails.
    fb.clear(stencil=0)
    away = planar.stencil_shadow(fb, v.view_proj, g.positions, g.object_triangles([0]), pos, tris, m, planes,
                                 7, PolygonOffset(1.0, 4.0))
    assert not away.any()


def test_only_planar_receivers_are_shadowed_and_the_others_are_reported():
    frame = render(load("stairs"), "planar")
    (skip,) = passes_named(frame, "shadow:spot:stairs")
    assert skip["status"] == "skipped" and "not planar" in skip["reason"]
    (ran,) = passes_named(frame, "shadow:spot:floor")
    assert ran["status"] == "ran"
    stairs = frame.object_id == 1
    assert np.all(frame.shadow[0][stairs] == 1.0)
    # The ball (role occluder) is not a receiver: no pass for it.
    assert not passes_named(frame, "shadow:spot:ball")
    assert set(np.unique(frame.shadow)) <= {0.0, 1.0}


# ----------------------------------------------------------------------------- against the oracle


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    from harness.cache import ReferenceCache

    return ReferenceCache(tmp_path_factory.mktemp("planar") / "cache")


def oracle_of(mi, cache, scene):
    from harness.reference import ReferenceSettings, oracles

    return oracles(mi, scene, ReferenceSettings(area_samples=4), cache)


def hard(mi, cache, scene, shadow_or_frame, object_ids=None):
    """acne/leak/edge of light 0 (the scenes here have one hard light), optionally over
    the pixels of some objects only."""
    from harness import metrics

    orc = oracle_of(mi, cache, scene)
    frame = shadow_or_frame
    valid = metrics.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[0])
    if object_ids is not None:
        valid &= np.isin(orc.object_id, object_ids)
    lit = np.nan_to_num(orc.hard[0]) > 0.5
    return {k: m.value for k, m in metrics.hard_shadow_metrics(frame.shadow[0], lit, valid, 2.0).items()}


@pytest.mark.mitsuba
def test_box_on_plane_is_exact_on_the_floor(mi, cache):
    from harness.compare import hard_metrics

    scene = load("box_on_plane")
    frame = render(scene, "planar")
    found = {k: m.value for k, m in hard_metrics(scene, frame, oracle_of(mi, cache, scene), 2.0).items()}
    assert found["acne_rate"] == 0.0
    assert found["leak_rate"] <= 0.001
    assert found["edge_error"] <= 0.01


@pytest.mark.mitsuba
def test_false_shadow_is_detected_and_clipped(mi, cache):
    scene = load("false_shadow")
    on = render(scene, "planar", {"clip_false": True})
    off = render(scene, "planar", {"clip_false": False})
    (p,) = passes_named(on, "shadow:low:floor")
    assert "12 occluder vertices at or above the light's plane" in p["reason"] and "clipped" in p["reason"]
    m_on = hard(mi, cache, scene, on)
    assert m_on["acne_rate"] == 0.0 and m_on["leak_rate"] <= 0.001 and m_on["edge_error"] <= 0.01
    # With the raw matrix as the model matrix the pipeline's homogeneous clipping
    # already drops the w < 0 part (an anti-shadow fragment can never land on a
    # visible receiver pixel: its point is behind the camera), so the images agree.
    np.testing.assert_array_equal(on.shadow, off.shadow)
    # The anti-shadow itself: the same stencil pass with the projection divided by w
    # in world space first (what clipping protects from) darkens the wrong side.
    v = prepare(scene, PassLog())
    fb, _ = camera_pass(v, PassLog())
    g = v.geo
    plane = scene.objects[0].mesh.plane()
    light_h, _ = homogeneous_position(scene.lights[0])
    m = transforms.planar_shadow(plane, light_h)
    h = np.c_[g.positions, np.ones(len(g.positions))] @ m.T
    with np.errstate(divide="ignore", invalid="ignore"):
        divided = h[:, :3] / h[:, 3:]
    occ = g.object_triangles([1])
    assert np.all(np.isfinite(divided[np.unique(occ)]))
    shadowed = planar.stencil_shadow(fb, v.view_proj, g.positions, g.object_triangles([0]), divided, occ, None, (),
                                     1, PolygonOffset(-1.0, -4.0))
    naive = dataclasses.replace(on, shadow=np.where(shadowed, 0.0, 1.0).reshape(1, SIZE, SIZE))
    m_naive = hard(mi, cache, scene, naive)
    assert m_naive["acne_rate"] > 0.1  # anti-shadow: darkened where the oracle is lit
    assert m_naive["leak_rate"] > 0.5  # and the true wedge towards the horizon is lost


@pytest.mark.mitsuba
def test_geometry_behind_the_receiver_casts_false_shadows_unless_clipped(mi, cache):
    # two_mirrors: the floor reaches behind both mirrors' planes; projected from the
    # light it lands on the mirrors.
    scene = load("two_mirrors")
    off = hard(mi, cache, scene, render(scene, "planar", {"clip_false": False}))
    on_frame = render(scene, "planar")
    on = hard(mi, cache, scene, on_frame)
    assert off["acne_rate"] > 0.1
    assert on["acne_rate"] == 0.0 and on["leak_rate"] <= 0.001 and on["edge_error"] <= 0.01
    (p,) = passes_named(on_frame, "shadow:key:mirror_left")
    assert "behind the receiver" in p["reason"]


@pytest.mark.mitsuba
def test_non_planar_receivers_stay_lit_while_the_floor_is_right(mi, cache):
    scene = load("stairs")
    frame = render(scene, "planar")
    stairs = hard(mi, cache, scene, frame, [1])
    floor = hard(mi, cache, scene, frame, [0])
    assert stairs["leak_rate"] == 1.0  # the ball's shadow on the stairs is missed, as reported
    assert floor["acne_rate"] == 0.0
    scene = load("torus_self_shadow")
    frame = render(scene, "planar")
    floor = hard(mi, cache, scene, frame, [0])
    assert floor["acne_rate"] == 0.0 and floor["leak_rate"] <= 0.001 and floor["edge_error"] <= 0.01
    (p,) = passes_named(frame, "shadow:key:torus")
    assert p["status"] == "skipped" and "not planar" in p["reason"]
