"""`shadow_volume`: raw stencil counts against analytic shadows, z-pass / z-fail and
silhouette / per-triangle agreement, finite extrusion, several lights, area lights as
points, the auto rule, and the exact-technique acceptance against the ray-traced oracle
(marker `mitsuba`)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from rasterizer import lights, render
from rasterizer.frame import PassLog
from rasterizer.passes import camera_pass, prepare
from rasterizer.techniques import TechniqueError, registry
from rasterizer.techniques import shadow_volume as sv
from scenes import shapes
from scenes.loader import load
from scenes.model import Camera, DirectionalLight, Material, Object, PointLight, RectLight, Scene

from pixel_centres import pixel_rays

HARD_SCENES = ["box_on_plane", "stairs", "torus_self_shadow", "false_shadow", "eye_in_shadow", "grazing_light",
               "two_mirrors"]


def place(name, mesh, material="m", translate=(0, 0, 0), rotate=(0, 0, 0), role="auto"):
    m = shapes.compose_transform(translate, rotate, (1, 1, 1))
    return Object(name, "mesh", {}, m, material, shapes.transform_mesh(mesh, m), role)


def stencil(scene, index=0, mode="auto", volumes="silhouette", extrusion=0.0):
    """The raw stencil (H, W) uint8 after light `index`'s volume pass, and the camera's
    visibility mask (H, W) bool."""
    log = PassLog()
    v = sv.view_for(prepare(scene, log), extrusion)
    fb, vis = camera_pass(v, log)
    reason = sv.stencil_pass(v, fb, sv.casters(v), index, mode, volumes, extrusion)
    return fb.stencil.copy(), vis.mask.copy(), reason


# --- raw stencil counting ------------------------------------------------------------

LIGHT = np.array([0.4, 4.0, 0.3])
# Two occluder squares (centre x, height y, centre z, half size), overlapping in shadow;
# the lower one subdivided, so its per-triangle volumes share many internal edges.
QUADS = [(-0.35, 1.5, 0.0, 0.6, 3), (0.45, 2.2, 0.2, 0.5, 1)]


def quads_scene(size=96):
    cam = Camera((0.2, 7.0, 3.0), (0.0, 0.0, 0.0), (0, 1, 0), 50.0, 0.1, 50.0, size, size)
    objects = [place("floor", shapes.plane((12.0, 12.0)))]
    for k, (x, y, z, h, sub) in enumerate(QUADS):
        objects.append(place(f"quad{k}", shapes.plane((2 * h, 2 * h), sub), translate=(x, y, z)))
    return Scene("quads", "test", (), cam, (PointLight(tuple(LIGHT), (20.0, 20.0, 20.0)),),
                 {"m": Material("m")}, tuple(objects))


def expected_counts(position: np.ndarray) -> np.ndarray:
    """(H, W) number of squares between each point and the light (analytic)."""
    count = np.zeros(position.shape[:2], np.int64)
    p = position.astype(np.float64)
    for x, y, z, h, _ in QUADS:
        t = (y - p[..., 1]) / (LIGHT[1] - p[..., 1])
        q = p + t[..., None] * (LIGHT - p)
        inside = (np.abs(q[..., 0] - x) < h) & (np.abs(q[..., 2] - z) < h)
        count += (t > 1e-6) & (t < 1) & inside
    return count


def off_boundary(labels: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Pixels of mask whose 8 neighbours (all in mask) carry the same label."""
    keep = mask.copy()
    h, w = labels.shape
    pad_l = np.pad(labels, 1, mode="edge")
    pad_m = np.pad(mask, 1, constant_values=False)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            keep &= pad_l[1 + di:1 + di + h, 1 + dj:1 + dj + w] == labels
            keep &= pad_m[1 + di:1 + di + h, 1 + dj:1 + dj + w]
    return keep


@pytest.mark.parametrize("mode", ["zpass", "zfail", "auto"])
def test_stencil_counts_the_squares_between_point_and_light(mode):
    scene = quads_scene()
    frame = render(scene, "shadow_volume", {"mode": mode})
    counts, mask, _ = stencil(scene, mode=mode)
    want = expected_counts(frame.position)
    core = off_boundary(want, mask)
    assert core.mean() > 0.8
    np.testing.assert_array_equal(counts[core], want[core])
    # Every count occurs; internal edges of the subdivided square cancel exactly (no
    # stray ±1 lines: nothing above 2 and no wrapped 255 anywhere).
    assert {int(n): int((want[core] == n).sum()) > 30 for n in (0, 1, 2)} == {0: True, 1: True, 2: True}
    assert counts[mask].max() == 2
    # The technique's shadow factor is "count == 0".
    np.testing.assert_array_equal(frame.shadow[0][mask], (counts[mask] == 0).astype(np.float32))


def test_per_triangle_volumes_count_every_crossed_triangle():
    """Per-triangle volumes orient every triangle towards the light, so a floor point
    behind a convex box lies in the volumes of the two triangles its light ray crosses;
    the box's silhouette volume counts it once."""
    cam = Camera((0.0, 6.0, 4.0), (0.0, 0.0, 0.0), (0, 1, 0), 45.0, 0.1, 50.0, 64, 64)
    objects = (place("floor", shapes.plane((10.0, 10.0))), place("box", shapes.box((1, 1, 1)), translate=(0, 1.0, 0)))
    scene = Scene("box", "test", (), cam, (PointLight((0.8, 4.0, 0.5), (20.0, 20.0, 20.0)),), {"m": Material("m")},
                  objects)
    sil, mask, _ = stencil(scene, volumes="silhouette")
    tri, _, _ = stencil(scene, volumes="triangle")
    assert set(np.unique(sil[mask])) == {0, 1} and (sil[mask] == 1).sum() > 50
    np.testing.assert_array_equal(tri[mask], 2 * sil[mask])


@pytest.mark.parametrize("name", ["box_on_plane", "torus_self_shadow", "grazing_light", "two_mirrors"])
def test_zpass_and_zfail_agree_when_the_eye_is_outside_every_volume(name):
    scene = load(name, 64, 64)
    zpass, mask, _ = stencil(scene, mode="zpass")
    zfail, _, _ = stencil(scene, mode="zfail")
    assert 0 < (zpass[mask] > 0).mean() < 0.5
    np.testing.assert_array_equal(zpass[mask], zfail[mask])
    tri, _, _ = stencil(scene, mode="zfail", volumes="triangle")
    np.testing.assert_array_equal(tri[mask] == 0, zfail[mask] == 0)


def test_eye_in_shadow_breaks_zpass_and_auto_picks_zfail():
    """The camera sits under the slab: z-pass inverts the image's shadows (every count
    off by the one volume the eye is in); auto chooses z-fail for the slab."""
    scene = load("eye_in_shadow", 64, 64)
    zpass, mask, _ = stencil(scene, mode="zpass")
    zfail, _, _ = stencil(scene, mode="zfail")
    auto, _, reason = stencil(scene, mode="auto")
    np.testing.assert_array_equal(auto[mask], zfail[mask])
    assert 0.1 < (zfail[mask] == 0).mean() < 0.9
    # The near plane cuts the slab's volume away in front of every pixel: z-pass misses
    # exactly that one entry everywhere (lit points read 255, shadowed ones 0).
    np.testing.assert_array_equal(zpass[mask], (zfail[mask].astype(int) - 1) % 256)
    zfail_part = reason.split("z-fail:")[1]
    assert "slab" in zfail_part and "ball_in_shadow" not in zfail_part


# A slab under a point light, the eye in its shadow looking steeply down at the floor
# (so that view directions inside the slab's cone from the light, where z-fail's far
# cap at infinity is seen, are in the image), and the shadow's far edge in view too.
SLAB_LIGHT = np.array([0.0, 8.0, 0.0])
SLAB_CENTRE, SLAB_HALF = np.array([0.0, 4.0, 0.0]), np.array([3.0, 0.15, 3.0])


def slab_scene(size=64):
    cam = Camera((0.3, 2.0, 0.2), (0.0, 0.0, -2.8), (0, 1, 0), 60.0, 0.1, 100.0, size, size)
    objects = (place("floor", shapes.plane((40.0, 40.0))),
               place("slab", shapes.box(tuple(2 * SLAB_HALF)), translate=tuple(SLAB_CENTRE)))
    return Scene("slab", "test", (), cam, (PointLight(tuple(SLAB_LIGHT), (50.0, 50.0, 50.0)),),
                 {"m": Material("m")}, objects)


def segment_meets_slab(p, q):
    """(…) bool: the open segment p → q (…, 3) meets the slab (slab test on its box)."""
    d = q - p
    lo, hi = SLAB_CENTRE - SLAB_HALF, SLAB_CENTRE + SLAB_HALF
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - p) / d, (hi - p) / d
    enter = np.nanmax(np.minimum(t1, t2), axis=-1)
    leave = np.nanmin(np.maximum(t1, t2), axis=-1)
    return (enter <= leave) & (leave > 1e-9) & (enter < 1.0)


def test_zfail_far_cap_at_the_default_suite_settings_against_ray_cast_visibility():
    """The default suite runs shadow_volume at its defaults (mode auto, silhouette
    volumes, extrusion 0: volumes to infinity). With the eye inside the slab's volume,
    auto counts the slab (and the floor) by z-fail, whose far cap — the back-facing
    triangles at infinity — is behind every visible point: it is the one volume face
    those points count wherever the view direction lies in the slab's cone from the
    light. The shadow factor must equal exact visibility, ray-cast here in closed form
    (floor y = 0 from the camera's pixel centres, then the segment to the point light
    against the slab box), on every floor pixel off the 1-px boundary of that visibility
    (tolerance: only boundary pixels may differ)."""
    from harness.run import default_suite

    assert all(c.params == {} for c in default_suite().cases if c.technique == "shadow_volume")
    defaults = registry()["shadow_volume"].resolve({})
    assert (defaults["mode"], defaults["volumes"], defaults["extrusion"]) == ("auto", "silhouette", 0.0)
    scene = slab_scene()
    frame = render(scene, "shadow_volume")
    assert frame.params == defaults
    eye, d = pixel_rays(scene.camera)
    assert segment_meets_slab(eye, SLAB_LIGHT)  # the eye is in the slab's shadow
    zfail = next(p["reason"] for p in frame.passes if p["name"].startswith("stencil")).split("z-fail:")[1]
    assert "slab" in zfail
    t = -eye[1] / d[..., 1]
    hit = eye + t[..., None] * d
    floor = (d[..., 1] < 0) & (np.abs(hit[..., 0]) < 20) & (np.abs(hit[..., 2]) < 20)
    np.testing.assert_array_equal(frame.object_id == 0, floor)
    lit = ~segment_meets_slab(hit, np.broadcast_to(SLAB_LIGHT, hit.shape))
    core = off_boundary(lit, floor)
    # Not vacuous: lit and shadowed floor in view, and many shadowed pixels see the far
    # cap (their view direction, from the light, passes through the slab).
    in_cone = segment_meets_slab(np.broadcast_to(SLAB_LIGHT, d.shape), SLAB_LIGHT + 100.0 * d)
    assert (core & lit).sum() > 200 and (core & ~lit & in_cone).sum() > 200 and (core & ~lit & ~in_cone).sum() > 200
    np.testing.assert_array_equal(frame.shadow[0][core], lit[core].astype(np.float32))


def test_near_clip_volume_rule():
    scene = load("eye_in_shadow", 32, 32)
    v = sv.view_for(prepare(scene, PassLog()), 0.0)
    rect = sv.near_rectangle(v)
    assert np.allclose(np.linalg.norm(rect[0] - rect[2]), 2 * 0.1 * np.tan(np.radians(30)) * np.sqrt(2))
    point = sv.near_clip_planes(rect, lights.light_point(scene.lights[0]))
    above = np.array([[-0.1, 5, 0.4], [0.1, 5, 0.4], [0, 5.2, 0.6]])  # between the light (y = 8) and the eye
    assert sv.meets(point, above)
    assert not sv.meets(point, above + [0, -4.5, 0])  # below the eye
    assert not sv.meets(point, above + [3, 0, 0])  # off to the side
    sun = sv.near_clip_planes(rect, lights.LightPoint(None, np.array([0.0, -1.0, 0.0])))
    column = rect.mean(axis=0) + np.array([[-0.01, 100, 0], [0.01, 100, 0], [0, 100.1, 0.01]])
    assert sv.meets(sun, column)  # straight above the near rectangle, however high
    assert not sv.meets(sun, above)  # above the eye's side but not over the rectangle
    assert not sv.meets(sun, column - [0, 101, 0])  # below it
    # A light in the near plane: degenerate, conservatively z-fail.
    in_plane = lights.LightPoint(rect.mean(axis=0) + (rect[1] - rect[0]) * 10, None)
    assert sv.near_clip_planes(rect, in_plane) is None and sv.meets(None, above)


def test_closed_library_shapes_get_silhouette_volumes_and_planes_fall_back():
    scene = load("two_mirrors", 32, 32)
    v = prepare(scene, PassLog())
    closed = {c.name: c.closed for c in sv.casters(v)}
    assert closed == {"floor": False, "mirror_left": False, "mirror_right": False, "ball": True, "cube": True}
    c = next(c for c in sv.casters(v) if c.name == "cube")
    assert len(c.edges) == 18 and len(c.points) == 8  # welded: 8 corners, 12 + 6 diagonal edges


# --- extrusion, lights, frame ---------------------------------------------------------


def test_finite_extrusion():
    scene = load("grazing_light", 64, 64)
    infinite = render(scene, "shadow_volume").shadow
    long = render(scene, "shadow_volume", {"extrusion": 50.0}).shadow
    short = render(scene, "shadow_volume", {"extrusion": 0.5}).shadow
    np.testing.assert_array_equal(long, infinite)
    assert (short < 0.5).sum() < 0.5 * (infinite < 0.5).sum()
    assert ((short < 0.5) <= (infinite < 0.5)).all()  # a shorter volume only loses shadow


def test_several_lights_each_from_its_own_stencil_pass():
    base = load("box_on_plane", 64, 64)
    second = PointLight((-2.5, 4.0, 0.5), (30.0, 30.0, 30.0), "fill")
    sun = DirectionalLight((0.3, -1.0, -0.2), (1.0, 1.0, 1.0), "sun")
    both = dataclasses.replace(base, lights=base.lights + (second, sun))
    frame = render(both, "shadow_volume")
    for index, light in enumerate(both.lights):
        alone = render(dataclasses.replace(base, lights=(light,)), "shadow_volume")
        np.testing.assert_array_equal(frame.shadow[index], alone.shadow[0])
        assert (alone.shadow[0] < 0.5).sum() > 20
    assert not np.array_equal(frame.shadow[0], frame.shadow[1])
    names = [p["name"] for p in frame.passes]
    assert {"stencil:key", "stencil:fill", "stencil:sun"} <= set(names)


def test_area_light_is_a_point_at_its_centre():
    base = load("box_on_plane", 64, 64)
    rect = RectLight((1.0, 4.0, 1.0), (0.5, 0.0, 0.0), (0.0, 0.0, -0.5), (5.0, 5.0, 5.0), "panel")
    point = PointLight((1.0, 4.0, 1.0), (5.0, 5.0, 5.0))
    area = render(dataclasses.replace(base, lights=(rect,)), "shadow_volume")
    ref = render(dataclasses.replace(base, lights=(point,)), "shadow_volume")
    same = (area.object_id == ref.object_id) & (ref.object_id >= 0)
    np.testing.assert_array_equal(area.shadow[0][same], ref.shadow[0][same])
    assert (ref.shadow[0][same] < 0.5).sum() > 20
    reason = next(p["reason"] for p in area.passes if p["name"] == "stencil:panel")
    assert "treated as a point light at its centre" in reason


def test_frame_matches_forward_where_lit_and_depth_is_the_scene_cameras():
    scene = load("torus_self_shadow", 64, 64)
    frame = render(scene, "shadow_volume")
    fwd = render(scene, "forward")
    np.testing.assert_array_equal(frame.object_id, fwd.object_id)
    hit = fwd.object_id >= 0
    np.testing.assert_allclose(frame.depth[hit], fwd.depth[hit], atol=2e-6)
    assert (frame.depth[~hit] == 1).all()
    lit = frame.shadow[0] == 1
    np.testing.assert_array_equal(frame.color[lit], fwd.color[lit])
    dark = hit & ~lit
    assert tuple(scene.ambient) == (0.0, 0.0, 0.0)  # so a shadowed pixel gets no light at all
    assert dark.sum() > 50 and (frame.color[dark] == 0).all()
    assert (fwd.color[dark].sum(-1) > 0).mean() > 0.5  # mostly floor that forward lights


def test_registered_with_checked_params():
    tech = registry()["shadow_volume"]
    assert tech.resolve({}) == {"mode": "auto", "volumes": "silhouette", "extrusion": 0.0, "casters": "all",
                                "area_samples": 16}
    with pytest.raises(TechniqueError, match="unknown parameter"):
        tech.resolve({"bias": 1})
    with pytest.raises(TechniqueError, match="not one of"):
        tech.resolve({"mode": "zmiddle"})
    with pytest.raises(TechniqueError):
        tech.resolve({"extrusion": -1})


# --- against the ray-traced oracle -----------------------------------------------------


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


def hard(mi, scene, cache: Path, params=None):
    from harness.cache import ReferenceCache
    from harness.compare import hard_metrics
    from harness.reference import ReferenceSettings, oracles

    orc = oracles(mi, scene, ReferenceSettings(area_samples=4), ReferenceCache(cache))
    frame = render(scene, "shadow_volume", params)
    return {k: m.value for k, m in hard_metrics(scene, frame, orc, 2.0).items()}


@pytest.mark.mitsuba
def test_exact_on_every_hard_light_library_scene(mi, tmp_path):
    for name in HARD_SCENES:
        got = hard(mi, load(name, 128, 128), tmp_path / "cache")
        assert got["acne_rate"] == 0.0 and got["leak_rate"] == 0.0 and got["edge_error"] <= 0.02, (name, got)


@pytest.mark.mitsuba
def test_eye_in_shadow_zpass_wrong_zfail_exact(mi, tmp_path):
    scene = load("eye_in_shadow", 128, 128)
    zpass = hard(mi, scene, tmp_path / "cache", {"mode": "zpass"})
    zfail = hard(mi, scene, tmp_path / "cache", {"mode": "zfail"})
    print("eye_in_shadow z-pass", zpass, "z-fail", zfail)
    assert zpass["acne_rate"] > 0.5 and zpass["leak_rate"] > 0.5
    assert zfail["acne_rate"] == 0.0 and zfail["leak_rate"] == 0.0 and zfail["edge_error"] <= 0.02


@pytest.mark.mitsuba
def test_receiver_role_stairs_do_cast_in_the_ground_truth(mi, tmp_path):
    """Why `casters` defaults to all: the stairs (role "receiver") shadow the floor."""
    scene = load("stairs", 128, 128)
    roles = hard(mi, scene, tmp_path / "cache", {"casters": "roles"})
    assert roles["leak_rate"] > 0.05 and roles["acne_rate"] == 0.0
