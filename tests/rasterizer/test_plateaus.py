"""`plateaus`: Haines' soft planar shadows (hard projected shadow + a penumbra growing
outward with the occluder's height), against the area-light visibility oracle (128²)."""
from __future__ import annotations

import numpy as np
import pytest

import scenes
from rasterizer import render
from rasterizer.techniques import TechniqueError
from rasterizer.techniques import plateaus

SIZE = 128


def box_scene(tmp_path, bottom: float):
    """A square rect light (edge 1.5, height 4) over a floor and one 0.6 box whose bottom
    is `bottom` above the floor."""
    text = f"""
name = "plateau_box"
purpose = "One box at a chosen height under a rect light (plateaus test)."
features = ["planar_receiver", "area_light"]
[camera]
origin = [0.0, 5.5, 4.0]
target = [0.0, 0.0, 0.0]
fov_y = 40
near = 0.1
far = 100
width = {SIZE}
height = {SIZE}
[materials.grey]
albedo = [0.7, 0.7, 0.7]
[[lights]]
name = "panel"
type = "rect"
position = [0.6, 4.0, -0.4]
u = [1.5, 0.0, 0.0]
v = [0.0, 0.0, 1.5]
radiance = [10.0, 10.0, 10.0]
[[objects]]
name = "floor"
shape = "plane"
material = "grey"
size = [12.0, 12.0]
[[objects]]
name = "box"
shape = "box"
material = "grey"
size = [0.6, 0.6, 0.6]
translate = [0.0, {bottom + 0.3}, 0.0]
rotate = [0.0, 20.0, 0.0]
"""
    path = tmp_path / f"box_{bottom}.toml"
    path.write_text(text)
    return scenes.load(path)


def passes_named(frame, name):
    return [p for p in frame.passes if p["name"] == name]


# ----------------------------------------------------------------------------- no Mitsuba


def test_runs_on_area_light_and_stairs_without_nan():
    frame = render(scenes.load("area_light", SIZE, SIZE), "plateaus")
    assert np.isfinite(frame.color).all() and np.isfinite(frame.shadow).all()
    assert frame.shadow.min() == 0.0 and frame.shadow.max() == 1.0
    # Soft values exist (the penumbra), not only 0 and 1.
    assert ((frame.shadow > 0.05) & (frame.shadow < 0.95)).mean() > 0.02
    (floor,) = passes_named(frame, "shadow:panel:floor")
    assert floor["status"] == "ran" and "plateau" in floor["reason"]

    frame = render(scenes.load("stairs", SIZE, SIZE), "plateaus")
    assert np.isfinite(frame.color).all() and np.isfinite(frame.shadow).all()
    (stairs,) = passes_named(frame, "shadow:spot:stairs")
    assert stairs["status"] == "skipped" and "not planar" in stairs["reason"]
    (floor,) = passes_named(frame, "shadow:spot:floor")
    assert floor["status"] == "ran" and "hard planar shadow" in floor["reason"]


def test_point_light_is_the_hard_planar_shadow():
    scene = scenes.load("box_on_plane", SIZE, SIZE)
    ours = render(scene, "plateaus").shadow
    hard = render(scene, "planar").shadow
    np.testing.assert_array_equal(ours, hard)
    assert (ours == 0).any()


def test_unknown_and_bad_params_are_errors():
    scene = scenes.load("area_light", 32, 32)
    with pytest.raises(TechniqueError, match="unknown parameter 'radius'"):
        render(scene, "plateaus", {"radius": 2.0})
    with pytest.raises(TechniqueError, match="resolution"):
        render(scene, "plateaus", {"resolution": 0})
    with pytest.raises(TechniqueError, match="fit"):
        render(scene, "plateaus", {"fit": "everything"})


def test_plateau_factor_is_a_linear_ramp_of_the_height_scaled_width():
    # A half-plane hard shadow (columns < 20) with q = 0.5, width scale 2 → w = 1 world
    # unit = 10 texels of 0.1: f = (distance from the edge) / w, 1 beyond it.
    shadow = np.zeros((8, 64), bool)
    shadow[:, :20] = True
    q = np.where(shadow, 0.5, 0.0)
    f = plateaus.plateau_factor(shadow, q, 2.0, 0.1, 0.1)
    assert (f[:, :20] == 0).all()
    d = (np.arange(20, 64) - 19) * 0.1 - 0.05  # texel centre to the edge texel's border
    np.testing.assert_allclose(f[4, 20:], np.minimum(1.0, d / 1.0), atol=1e-6)
    # Contact (q = 0): no penumbra at all.
    assert (plateaus.plateau_factor(shadow, np.zeros_like(q), 2.0, 0.1, 0.1)[:, 20:] == 1).all()


def test_shadow_factor_is_one_far_from_occluders(tmp_path):
    scene = box_scene(tmp_path, 1.2)
    frame = render(scene, "plateaus")
    obj = frame.object_id
    pos = frame.position
    # Hard shadow from the light's centre ≤ 0.6·4/(4 − 1.8) ≈ 1.1 m from the box (plus
    # its offset), penumbra ≤ 1.5·1.8/2.2 ≈ 1.2 m: beyond 3.5 m nothing can be dark.
    far = (obj == 0) & (np.hypot(pos[..., 0], pos[..., 2]) > 3.5)
    assert far.sum() > 500
    assert (frame.shadow[0][far] == 1.0).all()
    near = (obj == 0) & (np.hypot(pos[..., 0], pos[..., 2]) < 2.0)
    assert (frame.shadow[0][near] < 1.0).any()



#: The plate test's light height, light side, plate half-width and half-length.
PLATE_H, PLATE_A, PLATE_C, PLATE_L = 5.0, 1.5, 1.0, 3.0


def plate_scene(h: float, size: int = 96):
    """A square rect light (side A, facing down, centred over the origin at height H), a
    floor, and a thin plate |x| < C, |z| < L at height h; the camera looks straight down
    at the plate's right edge's penumbra."""
    from scenes import shapes
    from scenes.model import Camera, Material, Object, RectLight, Scene

    def place(name, mesh, translate=(0.0, 0.0, 0.0)):
        m = shapes.compose_transform(translate, (0, 0, 0), (1, 1, 1))
        return Object(name, "mesh", {}, m, "m", shapes.transform_mesh(mesh, m))

    w, edge = PLATE_A * h / (PLATE_H - h), PLATE_C * PLATE_H / (PLATE_H - h)
    height = max(1.5 * w / np.tan(np.radians(30.0)), h + 1.0)  # sees [edge − w, edge + 2w]
    cam = Camera((edge + w / 2, height, 0.0), (edge + w / 2, 0.0, 0.0), (0, 0, -1), 60.0, 0.1, 100.0, size, size)
    light = RectLight((0.0, PLATE_H, 0.0), (PLATE_A, 0.0, 0.0), (0.0, 0.0, PLATE_A), (10.0, 10.0, 10.0))
    objects = (place("floor", shapes.plane((30.0, 30.0))),
               place("plate", shapes.plane((2 * PLATE_C, 2 * PLATE_L)), (0.0, h, 0.0)))
    return Scene("plate", "test", (), cam, (light,), {"m": Material("m")}, objects)



@pytest.mark.parametrize("h", [0.8, 1.6])
def test_plateau_width_and_error_against_the_closed_form_visibility_of_a_plate_edge(h):
    """An absolute ceiling beside the ordering test against the oracle. A plate edge at
    x = C, height h, parallel to a side of a square light of side A at height H (no
    Mitsuba: the visibility is closed form). From a floor point x (|z| well inside the
    plate's length) the light points ℓ (along x) whose ray meets the plate are
    [x − (C + x)·H/h, x + (C − x)·H/h]; V = 1 − |that ∩ [−A/2, A/2]| / A, which is linear
    from 0 to 1 over the true penumbra [e − w/2, e + w/2], e = C·H/(H − h) the hard edge
    from the light's centre, w = A·h/(H − h) (similar triangles).
    1. Haines' plateau: s = 0 inside the hard edge, then (x − e)/w up to 1 (size = √area
       = A, radius_scale 1) — to within the texture's discretization, tol = 2 texels / w
       (one for the edge texel's placement, one for the bilinear lookup; texels of the
       'occluder' fit: the plate's projection grown by w, over `resolution`).
    2. So against the truth |s − V| ≤ ½ + tol: inside the hard edge s = 0 and V ≤ ½; on
       [e, e + w/2] V − s = ½ exactly (the method's known error: its umbra is the whole
       hard shadow); beyond, V = 1 and s ≥ ½. A wider plateau (or any uniformly larger
       error) breaks it; the error also reaches ½ there (it is this closed form)."""
    res = 1024
    scene = plate_scene(h)
    frame = render(scene, "plateaus", {"resolution": res})
    w, edge = PLATE_A * h / (PLATE_H - h), PLATE_C * PLATE_H / (PLATE_H - h)
    floor = frame.object_id == 0
    p = frame.position[floor].astype(np.float64)
    s = frame.shadow[0][floor].astype(np.float64)
    x = p[:, 0]
    straight = np.abs(p[:, 2]) < PLATE_L * PLATE_H / (PLATE_H - h) - 2 * w  # clear of the corners' penumbrae
    lo, hi = x - (PLATE_C + x) * PLATE_H / h, x + (PLATE_C - x) * PLATE_H / h
    v = 1.0 - np.clip(np.minimum(hi, PLATE_A / 2) - np.maximum(lo, -PLATE_A / 2), 0.0, None) / PLATE_A
    penumbra = straight & (v > 0) & (v < 1)
    ramp = straight & (x > edge) & (x < edge + w)
    assert penumbra.sum() > 300 and ramp.sum() > 300 and (straight & (x < edge - w / 2)).sum() > 300
    extent = np.array([2 * PLATE_C * PLATE_H / (PLATE_H - h), 2 * PLATE_L * PLATE_H / (PLATE_H - h)]) + 2 * w
    tol = 2.0 * extent.max() / res / w
    plateau = np.clip((x - edge) / w, 0.0, 1.0)
    assert np.abs(s - plateau)[straight].max() <= tol
    err = np.abs(s - v)[straight]
    assert err.max() <= 0.5 + tol
    assert err.max() >= 0.5 - tol


# ----------------------------------------------------------------------------- Mitsuba


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


def soft_against_oracle(mi, scene, cache_dir):
    """(frame, oracles, metrics over all valid pixels, metrics over the floor's valid
    pixels): the floor is the technique's receiver; the box's own faces are not shadowed
    by plateaus (a non-planar receiver) and add the same error at every height."""
    from harness import metrics
    from harness.compare import soft_metrics
    from harness.reference import ReferenceCache, ReferenceSettings, oracles

    orc = oracles(mi, scene, ReferenceSettings(area_samples=256), ReferenceCache(cache_dir))
    frame = render(scene, "plateaus")
    valid = metrics.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[0]) & (frame.object_id == 0)
    floor = metrics.soft_shadow_metrics(frame.shadow[0], np.nan_to_num(orc.area[0]), valid)
    return (frame, orc, {k: v.value for k, v in soft_metrics(scene, frame, orc).items()},
            {k: v.value for k, v in floor.items()})


@pytest.mark.mitsuba
def test_error_falls_as_the_occluder_gets_lower(mi, tmp_path):
    # Measured (128², 256 stratified light samples): penumbra_mae 0.471 / 0.484 / 0.549 and
    # floor-wide mean |s − V| 0.010 / 0.067 / 0.284 for bottoms at 0 / 0.8 / 1.6.
    # Between nearer heights penumbra_mae is nearly flat (0.471 at 0, 0.466 at 0.3): the
    # plateau's penumbra lies wholly outside the hard edge whereas the true one straddles
    # it, a per-pixel error that scales with the penumbra, so contact hardening shows in
    # the area of the error (the floor-wide mean) more than in its mean over the penumbra.
    mae, whole = [], []
    for bottom in (0.0, 0.8, 1.6):
        frame, orc, _, floor = soft_against_oracle(mi, box_scene(tmp_path, bottom), tmp_path / "cache")
        mae.append(floor["penumbra_mae"])
        from harness import metrics

        valid = metrics.valid_mask(frame.object_id, orc.object_id, facing=orc.facing[0]) & (frame.object_id == 0)
        whole.append(np.abs(frame.shadow[0] - np.nan_to_num(orc.area[0]))[valid].mean())
    assert np.all(np.isfinite(mae))
    assert mae[0] < mae[1] < mae[2], mae
    assert 3 * whole[0] < whole[1] and 3 * whole[1] < whole[2], whole


@pytest.mark.mitsuba
def test_umbra_at_contact(mi, tmp_path):
    scene = box_scene(tmp_path, 0.0)
    frame, orc, found, _ = soft_against_oracle(mi, scene, tmp_path / "cache")
    v = np.nan_to_num(orc.area[0], nan=1.0)
    s = frame.shadow[0]
    box = scene.objects[1].mesh.positions
    centre = box.mean(axis=0)
    normals = scene.objects[1].mesh.face_normals()
    axes = normals[np.abs(normals[:, 1]) < 0.5][:, [0, 2]]  # the side faces' normals (xz)
    a1 = axes[0]
    a2 = np.array([-a1[1], a1[0]])
    pos = frame.position.astype(np.float64)
    local = np.stack([pos[..., 0] - centre[0], pos[..., 2] - centre[2]], axis=-1)
    # The box face turned most directly away from the light, and the floor pixels just
    # beyond the middle of its bottom edge (within 8 cm, two pixels; 10 cm clear of the
    # corners, where the true shadow is a half-blocked light, V ≈ ½, at any occluder).
    to_light = np.asarray(scene.lights[0].position)[[0, 2]] - centre[[0, 2]]
    faces = [a1, -a1, a2, -a2]
    back = min(faces, key=lambda d: d @ to_light)
    side = np.array([-back[1], back[0]])
    beyond = local @ back - 0.3
    contact = ((frame.object_id == 0) & (orc.object_id == 0) & (beyond > 0.005) & (beyond < 0.08)
               & (np.abs(local @ side) < 0.2))
    assert contact.sum() > 5
    assert np.median(v[contact]) < 0.1  # the truth: an umbra at the contact
    assert np.mean(np.abs(s[contact] - v[contact])) < 0.1
    # Where the truth is an umbra (V ≤ 0.02) the technique is dark too.
    assert found["umbra_error"] < 0.05
