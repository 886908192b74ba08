"""`shadow_map`: frusta, cube-face table and seams, bias, PCF, depth formats, reuse of the
light's depth for sweeps — and acne / leak / edge rates against the exact oracle."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import scenes
from rasterizer import cubefaces, render, shadowlookup, shadowmaps, transforms
from rasterizer.frame import PassLog
from rasterizer.geometry import scene_geometry
from rasterizer.passes import camera_pass, prepare, surface
from rasterizer.techniques import TechniqueError, get
from rasterizer.techniques import shadow_map as smod
from scenes import shapes
from scenes.model import Camera, Material, Object, PointLight, Scene, SpotLight

SIZE = 128


def sized(name: str, n: int = SIZE) -> Scene:
    scene = scenes.load(name)
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=n, height=n))


def place(name, mesh, material="m", translate=(0, 0, 0)):
    m = shapes.compose_transform(translate, (0, 0, 0), (1, 1, 1))
    return Object(name, "mesh", {}, m, material, shapes.transform_mesh(mesh, m))


def floor_scene(light, objects=(), n=64) -> Scene:
    cam = Camera((0.0, 9.0, 9.0), (0.0, 0.0, 0.0), (0, 1, 0), 70.0, 0.1, 100.0, n, n)
    floor = place("floor", shapes.plane((30.0, 30.0), 4))
    return Scene("floor", "test", (), cam, (light,), {"m": Material("m")}, (floor, *objects))


# ----------------------------------------------------------------------------- cube faces


def test_cube_faces_follow_the_gl_table():
    """Each face's matrix maps a direction in that face to NDC (sc/|ma|, tc/|ma|) of
    GL's table, and matches the usual look_at orientation of cube-map faces."""
    origin = np.array([0.3, -1.2, 2.0])
    views = cubefaces.cube_views(origin)
    ups = [(0, -1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1), (0, -1, 0), (0, -1, 0)]
    for f in range(6):
        np.testing.assert_allclose(views[f], transforms.look_at(origin, origin + cubefaces.FACE_MA[f], ups[f]), atol=1e-12)
    proj = transforms.perspective(90.0, 1.0, 0.1, 10.0)
    rng = np.random.default_rng(3)
    d = rng.normal(size=(2000, 3))
    for v in d:
        f = int(np.argmax(np.abs(v))) * 2 + int(v[np.argmax(np.abs(v))] < 0)
        ma = cubefaces.FACE_MA[f] @ v
        assert ma == pytest.approx(np.abs(v).max())
        clip = proj @ views[f] @ np.append(origin + v, 1.0)
        ndc = clip[:2] / clip[3]
        np.testing.assert_allclose(ndc, [cubefaces.FACE_SC[f] @ v / ma, cubefaces.FACE_TC[f] @ v / ma], atol=1e-12)
        assert np.all(np.abs(ndc) <= 1 + 1e-12)


def test_cube_map_has_no_seams_on_a_plane_with_no_occluder():
    """A floor under a point light, nothing above it: with the slope bias a k×k kernel
    needs ((k + 1)/2 polygon-offset slopes), every point is fully lit — also the
    thousands of points within 1% of a face edge, where kernels cross into the next face."""
    light = PointLight((0.3, 2.0, -0.2), (10.0, 10.0, 10.0))
    scene = floor_scene(light)
    geo = scene_geometry(scene)
    rng = np.random.default_rng(1)
    xz = rng.uniform(-10, 10, (200_000, 2))
    pts = np.stack([xz[:, 0], np.zeros(len(xz)), xz[:, 1]], 1)
    a = np.sort(np.abs(pts - light.position), axis=1)
    seam = a[:, 2] - a[:, 1] < 0.01 * a[:, 2]
    assert seam.sum() > 1000
    up = np.tile([0.0, 1.0, 0.0], (len(pts), 1))
    for res in (256, 1024):
        for pcf in (1, 3, 5, 7):
            sm = shadowmaps.render_depth(geo, scene, 0, res, slope_bias=(pcf + 1) / 2 + 0.5)
            assert sm.kind == shadowmaps.KIND_CUBE and sm.depth.shape == (6, res, res)
            lit = shadowlookup.lookup(sm, pts, up, pcf=pcf)
            assert lit.min() == 1.0, (res, pcf, float(lit[seam].min()))
            poisson = shadowlookup.lookup(sm, pts, up, pcf=pcf, pcf_poisson=True)
            assert poisson.min() == 1.0
    # And through the whole technique: the camera's floor is lit everywhere.
    frame = render(scene, "shadow_map", {"slope_bias": 3.0, "pcf": 3})
    assert np.all(frame.shadow[0] == 1.0)
    # Without bias the same floor is covered in acne: the test above is not vacuous.
    sm = shadowmaps.render_depth(geo, scene, 0, 256)
    assert (shadowlookup.lookup(sm, pts, up) < 0.5).mean() > 0.3


def test_cube_map_shadow_of_a_box_is_found_in_every_face():
    """A box 1.5 from a point light along each face axis in turn: a point behind it is
    shadowed, a point along another axis is lit."""
    light_pos = np.array([0.0, 3.0, 0.0])
    for f in range(6):
        axis = cubefaces.FACE_MA[f]
        blocker = place("b", shapes.box((0.5, 0.5, 0.5)), translate=tuple(light_pos + 1.5 * axis))
        scene = floor_scene(PointLight(tuple(light_pos), (1.0, 1.0, 1.0)), (blocker,))
        sm = shadowmaps.render_depth(scene_geometry(scene), scene, 0, 256, slope_bias=2.0)
        behind = light_pos + 2.5 * axis + np.array([0.05, -0.03, 0.02])
        beside = light_pos + 2.5 * np.roll(axis, 1)  # another face's axis, above the floor
        np.testing.assert_array_equal(shadowlookup.lookup(sm, np.array([behind, beside])), [0.0, 1.0])


# ----------------------------------------------------------------------------- frusta


def test_directional_fit_covers_exactly_the_visible_points():
    scene = sized("grazing_light", 64)
    log = PassLog()
    v = prepare(scene, log)
    fb, vis = camera_pass(v, log)
    s = surface(v, vis, "phong", log)
    sm = shadowmaps.render_depth(v.geo, scene, 0, 512, receivers=s.position)
    assert sm.kind == shadowmaps.KIND_ORTHO and "camera-visible points" in sm.fit
    clip = np.c_[s.position, np.ones(len(s.position))] @ sm.view_proj[0].T
    ndc = clip[:, :3] / clip[:, 3:]
    # Every visible point is inside, the bounds are tight up to the 8-texel padding.
    assert np.all(np.abs(ndc) < 1.0)
    inner = 1.0 - 2.0 * shadowmaps.ORTHO_PAD_TEXELS / 512
    for axis in (0, 1):
        assert ndc[:, axis].min() == pytest.approx(-inner, abs=1e-6)
        assert ndc[:, axis].max() == pytest.approx(inner, abs=1e-6)
    # Casters in front of the receivers are inside the depth range (not near-clipped).
    assert ndc[:, 2].max() < 1.0 and sm.depth.min() > 0.0


def test_spot_frustum_and_points_outside_it_are_lit():
    spot = SpotLight((0.0, 4.0, 0.0), (0.0, -1.0, 0.0), (10.0, 10.0, 10.0), 30.0, 20.0)
    blocker = place("b", shapes.box((1.0, 0.2, 1.0)), translate=(0.0, 2.0, 0.0))
    scene = floor_scene(spot, (blocker,))
    sm = shadowmaps.render_depth(scene_geometry(scene), scene, 0, 256, slope_bias=2.0)
    assert sm.kind == shadowmaps.KIND_PERSPECTIVE and "fov 60°" in sm.fit
    pts = np.array([[0.0, 0.0, 0.0],  # under the blocker
                    [2.0, 0.0, 0.0],  # in the cone, beside the blocker's shadow
                    [9.0, 0.0, 0.0],  # outside the frustum
                    [0.0, 6.0, 0.0]])  # behind the light
    np.testing.assert_array_equal(shadowlookup.lookup(sm, pts), [0.0, 1.0, 1.0, 1.0])
    wide = dataclasses.replace(scene, lights=(dataclasses.replace(spot, cutoff_angle=80.0),))
    assert shadowmaps.render_depth(scene_geometry(wide), wide, 0, 64).kind == shadowmaps.KIND_CUBE


def test_area_lights_are_points_at_their_centre_without_their_emitter():
    for name in ("area_light", "mesh_sphere_light"):
        frame = render(sized(name, 48), "shadow_map", {"slope_bias": 2.0, "resolution": 256})
        depth = [p for p in frame.passes if p["name"] == "shadow_depth"]
        assert depth and "treated as a point at its centre" in depth[0]["reason"]
        assert "its own emitter not drawn" in depth[0]["reason"]
        # Not everything in shadow (the emitter itself would shadow all of it).
        assert (frame.shadow[0][frame.object_id >= 0] == 1.0).mean() > 0.5


# ----------------------------------------------------------------------------- bias, formats, PCF


def test_quantize_formats():
    z = np.linspace(0.0, 1.0, 10007)
    q16 = shadowmaps.quantize(z, "unorm16")
    np.testing.assert_allclose(q16 * 65535.0, np.rint(q16 * 65535.0), atol=1e-3)
    assert np.abs(q16 - z).max() <= 0.5 / 65535 + 1e-7
    q24 = shadowmaps.quantize(z, "unorm24")
    assert np.abs(q24 - z).max() <= 0.5 / (2**24 - 1) + 6e-8
    assert np.array_equal(shadowmaps.quantize(z, "float32"), z.astype(np.float32))


@pytest.mark.parametrize("pcf,poisson", [(1, False), (3, False), (5, False), (7, False), (3, True), (7, True)])
def test_pcf_offsets_are_centred(pcf, poisson):
    """The kernel is centred on the lookup: a k×k grid is the k² integer offsets
    −k//2 … k//2 in both axes (point-symmetric, mean exactly 0); pcf = 1 is the one centre
    sample. The Poisson disc (16 fixed points, not point-symmetric) is scaled by pcf/2
    and centred too: its mean is 0 (the published set's centroid is subtracted)."""
    off = shadowlookup.pcf_offsets(pcf, poisson)
    assert off.ndim == 2 and off.shape[1] == 2 and np.isfinite(off).all()
    if pcf == 1:
        np.testing.assert_array_equal(off, np.zeros((1, 2)))
        return
    if poisson:
        r = pcf / 2.0
        assert len(off) == len(shadowlookup.POISSON_16) == 16
        np.testing.assert_allclose(off, shadowlookup.POISSON_16 * r, rtol=0, atol=1e-12)
        np.testing.assert_allclose(off.mean(axis=0), 0.0, atol=1e-12)
        return
    h = pcf // 2
    mine = {(float(x), float(y)) for x, y in off}
    assert len(off) == len(mine) == pcf * pcf  # k² offsets, none twice
    assert mine == {(float(i), float(j)) for i in range(-h, h + 1) for j in range(-h, h + 1)}
    assert all((-x + 0.0, -y + 0.0) in mine for x, y in mine)  # symmetric: −o is in the set
    np.testing.assert_allclose(off.mean(axis=0), 0.0, atol=1e-15)


@pytest.mark.parametrize("pcf", [3, 5, 7])
def test_pcf_darkening_is_point_symmetric_about_a_straight_shadow_edge(pcf):
    """A straight shadow edge in a real depth pass: a directional light straight down, a
    slab covering x < 0 over the floor. The slab's texels end at an integer column E of
    the map (texel c covers [c, c + 1) in window units, the lookup takes floor(x + o)).
    A floor point at window coordinate E + d (d > 0 away from the slab) has, in each row of
    a centred k×k kernel, the offsets o < −d on the slab's texels: f(E + d) = 1 − #{o < −d}/k.
    So for every non-integer d

        f(E + d) + f(E − d) = 2 − (#{o < −d} + #{o < d}) / k = 2 − (#{o > d} + #{o < d}) / k = 1

    (o ↦ −o maps the offsets onto themselves): the darkening is point-symmetric about the
    edge; and f = 1 beyond k//2 texels on the lit side, 0 beyond it on the slab's (the
    kernel's reach). An off-centre kernel (offsets 0 … k − 1) breaks both."""
    from scenes.model import DirectionalLight

    light = DirectionalLight((0.0, -1.0, 0.0), (1.0, 1.0, 1.0))
    slab = place("slab", shapes.box((10.0, 0.2, 10.0)), translate=(-5.0, 2.0, 0.0))
    scene = floor_scene(light, (slab,))
    res = 128
    g = np.linspace(-4.0, 4.0, 9)
    receivers = np.array([[x, 0.0, z] for x in g for z in g])
    sm = shadowmaps.render_depth(scene_geometry(scene), scene, 0, res, receivers=receivers)
    assert sm.kind == shadowmaps.KIND_ORTHO

    def window(p):
        clip = np.c_[p, np.ones(len(p))] @ sm.view_proj[0].T
        return np.stack([(clip[:, 0] / clip[:, 3] + 1) * 0.5 * res, (1 - clip[:, 1] / clip[:, 3]) * 0.5 * res], 1)

    # Which window axis world x runs along (the other one is constant along x).
    w0, w1 = window(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    axis = int(np.argmax(np.abs(w1 - w0)))
    assert abs((w1 - w0)[1 - axis]) < 1e-9
    slope, at0 = (w1 - w0)[axis], w0[axis]  # window coordinate = at0 + slope·x
    # The edge E in the map: on the map's line through the middle, the slab's texels are
    # the nearer depth; E is the border between the last slab texel and the first floor one.
    line = sm.depth[0, int(w0[1 - axis])] if axis == 0 else sm.depth[0, :, int(w0[1 - axis])]
    z_slab, z_floor = float(line.min()), float(line.max())
    slab_texels = np.flatnonzero(line == z_slab)
    assert z_slab < z_floor and 0 < len(slab_texels) < res
    assert np.array_equal(slab_texels, np.arange(slab_texels[0], slab_texels[-1] + 1))  # one run
    if slope > 0:  # slab (x < 0) at low window coordinates
        edge, side = float(slab_texels[-1] + 1), 1.0
    else:
        edge, side = float(slab_texels[0]), -1.0
    assert abs(edge - at0) <= 1.0  # the rasterized edge is within a texel of the slab's x = 0
    bias = 0.5 * (z_floor - z_slab)  # floor vs floor lit, floor vs slab shadowed
    h = pcf // 2
    d = np.arange(0.25, h + 1.5, 0.5)  # non-integer texel distances
    x_of = lambda c: (c - at0) / slope
    lit_side = np.array([[x_of(edge + side * t), 0.0, 0.3] for t in d])
    dark_side = np.array([[x_of(edge - side * t), 0.0, 0.3] for t in d])
    up = np.tile([0.0, 1.0, 0.0], (len(d), 1))
    f_lit = shadowlookup.lookup(sm, lit_side, up, bias=bias, pcf=pcf).astype(np.float64)
    f_dark = shadowlookup.lookup(sm, dark_side, up, bias=bias, pcf=pcf).astype(np.float64)
    np.testing.assert_allclose(f_lit + f_dark, 1.0, atol=1e-6)
    assert np.all(f_lit[d > h] == 1.0) and np.all(f_dark[d > h] == 0.0)
    # The darkening really varies across the kernel (not a hard edge: the test sees PCF).
    assert len(np.unique(np.round(f_lit[d < h], 6))) == h


def test_normal_offset_and_slope_bias_each_remove_acne_on_a_floor():
    light = PointLight((1.0, 3.0, 0.5), (1.0, 1.0, 1.0))
    scene = floor_scene(light)
    geo = scene_geometry(scene)
    rng = np.random.default_rng(5)
    xz = rng.uniform(-6, 6, (50_000, 2))
    pts = np.stack([xz[:, 0], np.zeros(len(xz)), xz[:, 1]], 1)
    up = np.tile([0.0, 1.0, 0.0], (len(pts), 1))
    plain = shadowmaps.render_depth(geo, scene, 0, 512)
    acne = (shadowlookup.lookup(plain, pts, up) < 0.5).mean()
    assert acne > 0.2
    assert (shadowlookup.lookup(plain, pts, up, normal_offset=1.5) < 0.5).mean() == 0.0
    assert (shadowlookup.lookup(plain, pts, -up, normal_offset=1.5) < 0.5).mean() == 0.0  # flipped to face the light
    offset = shadowmaps.render_depth(geo, scene, 0, 512, slope_bias=1.0)
    assert (shadowlookup.lookup(offset, pts, up) < 0.5).mean() == 0.0
    # PCF gives fractional factors, in steps of 1/9 for a 3×3 kernel.
    f3 = shadowlookup.lookup(plain, pts, up, pcf=3)
    np.testing.assert_allclose(f3 * 9, np.rint(f3 * 9), atol=1e-4)
    assert 0.0 < f3.mean() < 1.0 and np.unique(f3).size > 3
    fp = shadowlookup.lookup(plain, pts, up, pcf=5, pcf_poisson=True)
    np.testing.assert_allclose(fp * 16, np.rint(fp * 16), atol=1e-4)
    assert 0.0 < fp.mean() < 1.0


def test_parameters_are_checked():
    tech = get("shadow_map")
    assert tech.resolve({})["bias"] == 0.0 and tech.resolve({})["slope_bias"] == 0.0
    assert tech.resolve({})["normal_offset"] == 0.0 and tech.resolve({})["resolution"] == 1024
    with pytest.raises(TechniqueError, match="odd"):
        render(sized("box_on_plane", 16), "shadow_map", {"pcf": 4})
    with pytest.raises(TechniqueError, match="depth_format"):
        tech.resolve({"depth_format": "unorm8"})
    with pytest.raises(TechniqueError, match="unknown parameter"):
        tech.resolve({"bais": 0.1})


# ----------------------------------------------------------------------------- sweep reuse


def test_sweep_reuses_the_depth_map_and_matches_render():
    scene = sized("stairs", 64)
    grid = [{"slope_bias": 1.0, "bias": b} for b in (0.0, 1e-4, 1e-3)] + [{"slope_bias": 1.0, "pcf": 3}]
    sw = smod.sweep(scene, grid)
    assert len(sw.maps) == 1  # one depth pass for all four sets
    for i, params in enumerate(grid):
        frame = render(scene, "shadow_map", params)
        np.testing.assert_array_equal(sw.frame(i).shadow, frame.shadow)
        np.testing.assert_array_equal(sw.frame(i).color, frame.color)
    statuses = {(p["name"], p["status"]) for p in sw.logs[1].passes}
    assert ("shadow_depth", "reused") in statuses and ("raster", "reused") in statuses
    assert ("shadow_depth", "ran") not in statuses


def test_a_32_value_bias_sweep_renders_the_light_depth_once():
    """32 bias values: one camera pass, one light-depth pass, one batched lookup; every
    later set reuses them (the timing is in `penumbra bench techniques`, not a test)."""
    scene = sized("grazing_light", 64)
    params = {"slope_bias": 1.0, "pcf": 3}
    grid = [{**params, "bias": float(b)} for b in np.linspace(0.0, 2e-3, 32)]
    sw = smod.sweep(scene, grid)
    assert len(sw.shadows) == 32 and len(sw.maps) == 1
    ran = [p["name"] for log in sw.logs for p in log.passes if p["status"] == "ran"]
    assert ran.count("shadow_depth") == 1 and ran.count("raster") == 1 and ran.count("shadow_lookup") == 1
    for log in sw.logs[1:]:
        assert {p["name"]: p["status"] for p in log.passes}["shadow_depth"] == "reused"


# ----------------------------------------------------------------------------- against the oracle


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.fixture(scope="module")
def truth(mi, tmp_path_factory):
    """scene name → (scene, oracles) at SIZE², from a cache private to this module."""
    from harness.cache import ReferenceCache
    from harness.reference import ReferenceSettings, oracles

    cache = ReferenceCache(tmp_path_factory.mktemp("shadow_map") / "cache")
    found = {}

    def get_truth(name):
        if name not in found:
            scene = sized(name)
            found[name] = (scene, oracles(mi, scene, ReferenceSettings(area_samples=4), cache))
        return found[name]

    return get_truth


def rates(truth, name, variations):
    """[{acne_rate, leak_rate, edge_error}] for each parameter set (one sweep)."""
    from harness.compare import hard_metrics

    scene, orc = truth(name)
    sw = smod.sweep(scene, variations)
    return [{k: m.value for k, m in hard_metrics(scene, sw.frame(i), orc, 2.0).items()} for i in range(len(variations))]


TUNING = [{"slope_bias": sb, "bias": b} for sb in (0.0, 0.5, 1.0, 2.0) for b in (0.0, 1e-4, 1e-3)] + [
    {"normal_offset": k} for k in (0.5, 1.0, 2.0)]


def tuned(found):
    """The first candidate of TUNING (least bias first within each family) with < 0.5% acne."""
    ok = [i for i, r in enumerate(found) if r["acne_rate"] < 0.005]
    assert ok, found
    return ok[0]


@pytest.mark.mitsuba
def test_grazing_light_acne_without_bias_and_none_with_a_tuned_bias(truth):
    found = rates(truth, "grazing_light", [{}] + TUNING)
    assert found[0]["acne_rate"] > 0.05, found[0]
    best = tuned(found[1:])
    assert TUNING[best] != {"slope_bias": 0.0, "bias": 0.0}
    assert found[1 + best]["acne_rate"] < 0.005
    assert found[1 + best]["leak_rate"] < 0.01
    assert found[1 + best]["edge_error"] < 0.05


@pytest.mark.mitsuba
def test_raising_the_bias_peter_pans(truth):
    """leak_rate grows (monotone up to a pixel or two) as the constant bias grows past the
    tuned one; acne stays gone."""
    biases = (0.0, 3e-3, 0.01, 0.03, 0.1)
    found = rates(truth, "grazing_light", [{"slope_bias": 1.0, "bias": b} for b in biases])
    leak = [r["leak_rate"] for r in found]
    assert leak[0] < 0.01 and leak[-1] > 0.5, leak
    assert all(b >= a - 0.02 for a, b in zip(leak, leak[1:])), leak
    assert all(r["acne_rate"] < 0.005 for r in found)
    edge = [r["edge_error"] for r in found]
    assert edge[-1] > edge[0]


@pytest.mark.mitsuba
@pytest.mark.parametrize("name,kind", [("box_on_plane", shadowmaps.KIND_CUBE), ("stairs", shadowmaps.KIND_PERSPECTIVE)])
def test_point_and_spot_lights_with_a_sensible_bias(truth, name, kind):
    scene, _ = truth(name)
    assert shadowmaps.render_depth(scene_geometry(scene), scene, 0, 16).kind == kind
    found = rates(truth, name, [{}] + TUNING + [{"slope_bias": 2.0, "pcf": 3}])
    assert found[0]["acne_rate"] > 0.05  # no bias: acne here too
    best = found[1 + tuned(found[1:])]
    assert best["acne_rate"] < 0.005 and best["leak_rate"] < 0.01 and best["edge_error"] < 0.05, best
    pcf = found[-1]
    assert pcf["acne_rate"] < 0.005 and pcf["leak_rate"] < 0.01 and pcf["edge_error"] < 0.05, pcf


@pytest.mark.mitsuba
def test_unorm16_shows_more_acne_than_float32_at_the_same_bias(truth):
    """At the least slope bias that clears float32's acne, unorm16 — receiver depth
    compared in float32, as GL's D_ref is — still shows acne: its stored depths round down
    by up to half a step. With the receiver rounded to unorm16 as well, rounding is
    monotone and equal codes compare lit, so at bias 0 unorm16 can never show *more* acne
    than float32 (stated here so the study reads it right). unorm24 matches float32."""
    slopes = (0.25, 0.5, 0.75, 1.0)
    grid = [{"slope_bias": sb, "depth_format": fmt, "quantize_receiver": q}
            for fmt, q in (("float32", True), ("unorm16", False), ("unorm24", False), ("unorm16", True))
            for sb in slopes]
    found = np.array([r["acne_rate"] for r in rates(truth, "grazing_light", grid)]).reshape(4, len(slopes))
    f32, u16, u24, u16q = found
    i = int(np.argmax(f32 < 0.005))
    assert f32[i] < 0.005
    assert u16[i] > 2.0 * f32[i] + 0.001, found
    assert np.all(u16[i:] >= f32[i:]), found  # from the tuned bias on (below it both are full of acne)
    np.testing.assert_allclose(u24, f32, atol=2e-4)
    assert np.all(u16q <= f32 + 1e-12), found


# ----------------------------------------------------------------------------- receiver plane


def _tilted_floor(light, n=96):
    """A 30 × 30 floor tilted 35° about x, nothing above it: every fragment is lit."""
    cam = Camera((0.0, 9.0, 9.0), (0.0, 0.0, 0.0), (0, 1, 0), 70.0, 0.1, 100.0, n, n)
    m = shapes.compose_transform((0, 0, 0), (35, 0, 0), (1, 1, 1))
    floor = Object("floor", "mesh", {}, m, "m", shapes.transform_mesh(shapes.plane((30.0, 30.0), 4), m))
    return Scene("tilted", "test", (), cam, (light,), {"m": Material("m")}, (floor,))


LIGHTS = {
    "spot": SpotLight((2.0, 12.0, 6.0), tuple(-np.array([2.0, 12.0, 6.0]) / np.linalg.norm([2.0, 12.0, 6.0])),
                      (80.0, 80.0, 80.0), 60.0, 50.0),
    "point": PointLight((2.0, 12.0, 6.0), (80.0, 80.0, 80.0)),
    "directional": None,
}


@pytest.mark.parametrize("kind", ["spot", "point", "directional"])
def test_receiver_plane_depth_keeps_a_wide_pcf_kernel_off_a_lit_tilted_floor(kind):
    """A 9 × 9 kernel on a tilted floor compares texels up to 4 texels away with the
    centre's depth: the far half of the kernel lies deeper and self-shadows the floor
    (acne) at a bias that a single compare needs. At the receiver plane's depth per
    sample the same bias leaves the floor lit (spot: perspective map, point: cube map
    with its seams, directional: ortho map)."""
    from scenes.model import DirectionalLight

    light = LIGHTS[kind] or DirectionalLight((-0.2, -1.0, -0.4), (3.0, 3.0, 3.0))
    scene = _tilted_floor(light)
    base = {"resolution": 256, "bias": 2e-5 if kind != "directional" else 1e-4, "pcf": 9}
    single = render(scene, "shadow_map", {**base, "pcf": 1})
    flat = render(scene, "shadow_map", base)
    plane = render(scene, "shadow_map", {**base, "receiver_plane": True})
    lit = (flat.object_id == 0) & (single.shadow[0] == 1.0)  # where one compare at this bias is lit
    assert lit.sum() > 2000
    assert flat.shadow[0][lit].mean() < 0.97  # the wide kernel's acne
    # lit everywhere, across the cube map's seams too
    assert plane.shadow[0][lit].min() >= 0.99 and plane.shadow[0][lit].mean() > 0.999


def test_receiver_plane_keeps_real_shadows_and_the_centre_sample():
    """It moves only the receiver depth of off-centre samples: an umbra stays dark,
    and pcf 1 is unchanged bit for bit."""
    scene = sized("box_on_plane", 192)
    tuned = {"normal_offset": 0.25, "bias": 0.00115}  # the default suite's: no acne at pcf 1
    one = render(scene, "shadow_map", tuned)
    one_plane = render(scene, "shadow_map", {**tuned, "receiver_plane": True})
    np.testing.assert_array_equal(one.shadow, one_plane.shadow)
    wide = render(scene, "shadow_map", {**tuned, "pcf": 5, "receiver_plane": True})
    umbra = (one.object_id == 0) & (one.shadow[0] == 0.0)
    core = umbra & np.roll(umbra, 4, 0) & np.roll(umbra, -4, 0) & np.roll(umbra, 4, 1) & np.roll(umbra, -4, 1)
    assert core.sum() > 100 and wide.shadow[0][core].max() == 0.0


# ----------------------------------------------------------------------------- bilinear compares


def _step_map(r=4):
    """An ortho map whose clip space is the world (view_proj = I): left half of the
    columns at depth 0.2 (an occluder), right half empty (1)."""
    depth = np.ones((1, r, r), np.float32)
    depth[0, :, : r // 2] = 0.2
    view_proj, origin = np.eye(4)[None], np.zeros(3)
    for a in (depth, view_proj, origin):  # read-only, as ShadowMap's arrays are (and the kernels then the same)
        a.flags.writeable = False
    return shadowmaps.ShadowMap(0, shadowmaps.KIND_ORTHO, depth, view_proj, origin, 2.0 / r, r,
                                "float32", 0.0, "none", "test")


def test_bilinear_cube_lookups_inside_a_face_equal_the_texel_by_texel_compare():
    """A bilinear tap whose 2 × 2 texels lie in one face takes one projection for the
    four (`_add_face_quad`); the same lookup at receiver-plane depths with zero normals
    (the plane's point is then p itself, texel by texel through `_cube_texel`) must give
    the same factors bit for bit, for points all around the light, seams included."""
    scene = scenes.load("box_on_plane", width=16, height=16)
    sm = shadowmaps.render_depth(scene_geometry(scene), scene, 0, 64)
    assert sm.kind == shadowmaps.KIND_CUBE
    rng = np.random.default_rng(3)
    d = rng.normal(size=(20_000, 3))
    pts = sm.origin + d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.5, 6.0, (len(d), 1))
    zero = np.zeros_like(pts)
    biases = np.array([0.0, 1e-3, 1e-2])
    for pcf in (1, 3):
        quad = shadowlookup.lookup(sm, pts, zero, biases, pcf=pcf, pcf_filter="bilinear")
        texels = shadowlookup.lookup(sm, pts, zero, biases, pcf=pcf, pcf_filter="bilinear", receiver_plane=True)
        np.testing.assert_array_equal(quad, texels)
        assert 0.05 < (quad < 1).mean() and ((quad > 0) & (quad < 1)).any()  # shadows and partial compares


def test_bilinear_compare_weights_the_four_compared_texels():
    """At window depth 0.5 the left texels shadow and the right ones light: across the
    edge at xw = 2 a LINEAR compare ramps from 0 (xw ≤ 1.5) to 1 (xw ≥ 2.5), the compare
    of each texel weighted by its bilinear weight; nearest steps at xw = 2."""
    sm = _step_map()
    xw = np.linspace(1.0, 3.0, 41)
    pos = np.column_stack([xw / 2 - 1, np.full_like(xw, 0.1), np.zeros_like(xw)])  # yw = 1.8, zref = 0.5
    linear = shadowlookup.lookup(sm, pos, pcf_filter="bilinear")
    nearest = shadowlookup.lookup(sm, pos)
    np.testing.assert_allclose(linear, np.clip(xw - 1.5, 0.0, 1.0), atol=1e-6)
    np.testing.assert_array_equal(nearest, (xw >= 2.0).astype(np.float32))
    # behind everything (zref = 0.1 < 0.2) every texel lights: 1 everywhere
    np.testing.assert_allclose(shadowlookup.lookup(sm, pos - [0, 0, 0.8], pcf_filter="bilinear"), 1.0, atol=1e-6)
    # outside the map the border is depth 1: a sample half outside on the right is lit
    edge = np.array([[1.0 - 0.1, 0.1, 0.0]])  # xw = 3.8: texels 3 and 4 (the border)
    assert shadowlookup.lookup(sm, edge, pcf_filter="bilinear")[0] == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("kind", ["spot", "point"])
def test_bilinear_compares_at_receiver_plane_depths_light_a_lit_floor_across_cube_seams(kind):
    """A bilinear compare reads texels a texel away from the sample: on the tilted floor
    at a small bias they self-shadow at the centre's depth, and at the receiver plane's
    depth per texel they do not — across the cube map's seams too (the neighbours of a
    face's edge texels are the next face's)."""
    scene = _tilted_floor(LIGHTS[kind])
    base = {"resolution": 256, "bias": 2e-5, "pcf_filter": "bilinear"}
    single = render(scene, "shadow_map", {"resolution": 256, "bias": 2e-5})
    lit = (single.object_id == 0) & (single.shadow[0] == 1.0)
    flat = render(scene, "shadow_map", base)
    plane = render(scene, "shadow_map", {**base, "receiver_plane": True})
    assert flat.shadow[0][lit].mean() < 0.99
    assert plane.shadow[0][lit].min() >= 0.99 and plane.shadow[0][lit].mean() > 0.999
    with pytest.raises(TechniqueError, match="pcf_filter"):
        render(scene, "shadow_map", {"pcf_filter": "cubic"})
