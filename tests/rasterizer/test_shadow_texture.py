"""`shadow_texture`: projective shadow images, against the exact ray-traced
visibility oracle (128² images)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import scenes
from rasterizer import render
from rasterizer.techniques import TechniqueError, get, shadow_texture as st
from rasterizer.lights import homogeneous_position as light_point

SIZE = 128


def load(name):
    return scenes.load(name, SIZE, SIZE)


def passes_named(frame, name):
    return [p for p in frame.passes if p["name"] == name]


# ----------------------------------------------------------------------------- no Mitsuba


def test_lookup_nearest_and_bilinear_with_an_uncovered_border():
    cov = np.zeros((4, 4), bool)
    cov[1, 2] = True  # texel row 1, column 2: centre at window (2.5, 1.5)
    vp = np.eye(4)  # world = clip: window x = (x + 1)·2, y = (1 − y)·2

    def world(wx, wy, w=1.0):
        return np.array([[(wx / 2 - 1) * w, (1 - wy / 2) * w, 0.0]]), w

    def at(wx, wy, bilinear):
        p, _ = world(wx, wy)
        return float(st.lookup(cov, vp, p, bilinear)[0])

    assert at(2.5, 1.5, False) == 1.0 and at(2.9, 1.1, False) == 1.0 and at(3.1, 1.5, False) == 0.0
    assert at(2.5, 1.5, True) == pytest.approx(1.0)
    assert at(3.0, 1.5, True) == pytest.approx(0.5)  # halfway to the uncovered neighbour
    assert at(3.0, 2.0, True) == pytest.approx(0.25)
    assert at(-3.0, 1.5, True) == 0.0 and at(9.0, 9.0, False) == 0.0  # outside: lit
    # Behind a point light (q_w ≤ 0): lit.
    behind = vp.copy()
    behind[3, 3] = -1.0
    assert float(st.lookup(cov, behind, world(2.5, 1.5)[0], False)[0]) == 0.0


@pytest.mark.parametrize("name", ["box_on_plane", "grazing_light", "stairs"])
def test_the_light_frustum_holds_every_occluder_vertex(name):
    scene = load(name)
    light_h, _ = light_point(scene.lights[0])
    pts = np.concatenate([o.mesh.positions for o in scene.objects if o.mesh.plane() is None])
    vp, note = st.light_frustum(pts, light_h, 512)
    assert note == ""
    q = np.c_[pts, np.ones(len(pts))] @ vp.T
    assert np.all(q[:, 3] > 0)
    ndc = q[:, :3] / q[:, 3:]
    assert np.abs(ndc).max() < 1.0
    assert np.abs(ndc[:, :2]).max() > 0.9  # and is fitted to them


def test_roles_follow_the_stated_rule():
    scene = load("two_mirrors")  # floor, mirror_left, mirror_right, ball, cube
    light_h, _ = light_point(scene.lights[0])
    receivers, occluders = st.roles(scene)
    assert receivers == occluders == [0, 1, 2, 3, 4]
    assert st.occluders_of(scene, 0, occluders, light_h) == [1, 2, 3, 4]  # the floor reaches behind the mirrors
    assert 0 not in st.occluders_of(scene, 1, occluders, light_h)  # the mirror stands on the floor
    assert 2 not in st.occluders_of(scene, 1, occluders, light_h)  # the other mirror is in front of it
    scene = load("stairs")  # floor (auto), stairs (receiver), ball (occluder)
    receivers, occluders = st.roles(scene)
    assert receivers == [0, 1] and occluders == [0, 2]
    light_h, _ = light_point(scene.lights[0])
    assert st.occluders_of(scene, 1, occluders, light_h) == [2]  # not the floor under it
    assert st.occluders_of(scene, 2, [2], light_h) == []  # never itself


def test_parameters_are_checked():
    tech = get("shadow_texture")
    assert tech.resolve({})["resolution"] == 512
    with pytest.raises(TechniqueError):
        tech.resolve({"filter": "cubic"})
    with pytest.raises(TechniqueError):
        tech.resolve({"resolution": 2})


# ----------------------------------------------------------------------------- against the oracle


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    from harness.cache import ReferenceCache

    return ReferenceCache(tmp_path_factory.mktemp("shadow_texture") / "cache")


def hard(mi, cache, scene, frame, object_ids=None):
    """acne/leak/edge (value, count) of light 0, optionally over some objects' pixels."""
    from harness import metrics
    from harness.reference import ReferenceSettings, oracles

    orc = oracles(mi, scene, ReferenceSettings(area_samples=4), cache)
    valid = metrics.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[0])
    if object_ids is not None:
        valid &= np.isin(orc.object_id, object_ids)
    lit = np.nan_to_num(orc.hard[0]) > 0.5
    return {k: (m.value, m.count) for k, m in metrics.hard_shadow_metrics(frame.shadow[0], lit, valid, 2.0).items()}


@pytest.mark.mitsuba
def test_stairs_a_non_planar_receiver(mi, cache):
    scene = load("stairs")
    frame = render(scene, "shadow_texture", {"resolution": 512})
    assert passes_named(frame, "shadow:spot:stairs")[0]["status"] == "ran"
    stairs = hard(mi, cache, scene, frame, [1])
    assert stairs["leak_rate"][1] > 100  # the ball's shadow lies on the stairs
    assert stairs["acne_rate"][0] == 0.0 and stairs["leak_rate"][0] == 0.0
    assert stairs["edge_error"][0] <= 0.02
    floor = hard(mi, cache, scene, frame, [0])
    assert floor["acne_rate"][0] == 0.0


@pytest.mark.mitsuba
def test_no_self_shadowing_by_construction(mi, cache):
    scene = load("torus_self_shadow")
    frame = render(scene, "shadow_texture")
    (p,) = passes_named(frame, "shadow:key:torus")
    assert p["status"] == "skipped" and "never shadows itself" in p["reason"]
    floor = hard(mi, cache, scene, frame, [0])
    assert floor["acne_rate"][0] == 0.0 and floor["leak_rate"][0] == 0.0 and floor["edge_error"][0] <= 0.01
    # From the library's light the camera sees no self-shadowed torus pixel; a light
    # from the side makes the torus shadow its own visible inner side.
    side = dataclasses.replace(scene, lights=(dataclasses.replace(scene.lights[0], position=(3.0, 3.0, 0.0)),))
    frame = render(side, "shadow_texture")
    torus = hard(mi, cache, side, frame, [1])
    assert torus["leak_rate"][1] > 100 and torus["leak_rate"][0] == 1.0  # never shadowed by itself
    assert torus["acne_rate"][0] == 0.0
    floor = hard(mi, cache, side, frame, [0])
    assert floor["acne_rate"][0] == 0.0 and floor["leak_rate"][0] == 0.0 and floor["edge_error"][0] <= 0.01


@pytest.mark.mitsuba
@pytest.mark.parametrize("name", ["box_on_plane", "grazing_light"])
def test_higher_resolution_lowers_edge_error(mi, cache, name):
    scene = load(name)
    edge = [hard(mi, cache, scene, render(scene, "shadow_texture", {"resolution": r, "filter": "nearest"}))
            ["edge_error"][0] for r in (16, 64, 1024)]
    assert edge[0] > edge[1] > edge[2]
    assert edge[0] > 0.05 and edge[2] <= 0.01
