"""The shadow half of `penumbra stress` (harness/stress_shadows.py): every result is
well formed, every bound holds on the current code, and the bounds can break — each
measures something (a wrong precision model, unclipped false shadows, a float64 depth
model, z-pass inside a volume)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from harness import stress_depth as sd
from harness import stress_shadow_common as ssc
from harness import stress_shadows as ss
from harness.cache import ReferenceCache
from harness.stress import StressContext, StressResult
from rasterizer import render
from rasterizer.passes import PassLog, camera_pass, prepare, surface
from rasterizer.techniques import TechniqueError, shadow_map
from rasterizer.geometry import camera_matrices

pytestmark = pytest.mark.mitsuba

SIZE = 64  # the size `penumbra stress --quick` uses
GROUPS = (sd.GROUP_DEPTH, sd.GROUP_CAMERA, ss.GROUP_GRAZING, ss.GROUP_PLANAR, ss.GROUP_VOLUME)


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    from harness.variant import activate, choose_variant

    mi = activate(choose_variant())
    return StressContext(mi, ReferenceCache(tmp_path_factory.mktemp("stress") / "cache"), quick=True, size=SIZE)


@pytest.fixture(scope="module")
def results(ctx):
    return ss.run(ctx)


def by_case(results, group: str, name: str) -> StressResult:
    """The one result of `group` whose case is `name`, or else starts with `name`."""
    found = [r for r in results if r.group == group and r.case == name] or \
        [r for r in results if r.group == group and r.case.startswith(name)]
    assert len(found) == 1, [r.case for r in found]
    return found[0]


# ----------------------------------------------------------------------------- the suite


def test_results_are_well_formed(results):
    assert all(isinstance(r, StressResult) for r in results)
    assert {r.group for r in results} == set(GROUPS)
    for group in GROUPS:
        cases = [r.case for r in results if r.group == group]
        assert len(cases) == len(set(cases)), f"{group}: duplicate case names"
    for r in results:
        assert r.bound.strip() and r.case.strip()
        assert isinstance(r.value, float) and isinstance(r.holds, bool)
        assert r.limit is None or (isinstance(r.limit, float) and math.isfinite(r.limit))
        assert math.isfinite(r.value) or not r.holds, f"{r.case}: NaN value cannot hold"
        # numbers: int, finite float or str; None where no pixel counted (valid JSON)
        assert all(v is None or isinstance(v, (int, str)) or (isinstance(v, float) and math.isfinite(v))
                   for v in r.numbers.values()), r.case
        assert r.numbers["nonfinite"] == 0, f"{r.case}: NaN/Inf in the frame"
        record = json.loads(json.dumps(r.as_record(), allow_nan=False))
        assert record["holds"] == r.holds and record["case"] == r.case


def test_quick_case_counts(results):
    """Quick: 3 formats × (fit + 2 ranges); camera (scene's own + 2 ranges); 2 angles ×
    4 bias kinds; 3 light heights; 2 eye positions × 3 modes."""
    counts = {g: sum(r.group == g for r in results) for g in GROUPS}
    assert counts == {sd.GROUP_DEPTH: 3 * (1 + len(sd.FARS_QUICK)), sd.GROUP_CAMERA: 1 + len(sd.FARS_QUICK),
                      ss.GROUP_GRAZING: len(ss.GRAZING_ANGLES_QUICK) * len(ss.BIAS_KINDS),
                      ss.GROUP_PLANAR: len(ss.PLANAR_HEIGHTS), ss.GROUP_VOLUME: 6}


def test_every_bound_holds_on_the_current_code(results):
    broken = [(r.group, r.case, r.value, r.limit) for r in results if not r.holds]
    assert not broken


def test_limited_bounds_compare_value_and_limit(results):
    """Where a bound has a limit, `holds` agrees with value vs limit (≤, or ≥ for the
    z-pass failure case, whose bound says the error must be large)."""
    for r in results:
        if r.limit is None:
            continue
        if "zpass is wrong" in r.bound:
            assert r.holds == (r.value >= r.limit)
        elif r.group == sd.GROUP_CAMERA:
            assert r.holds == (abs(r.value - r.numbers["predicted"]) <= sd.Z_FIGHT_TOLERANCE)
        else:
            assert r.holds == (r.value <= r.limit), r.case


# ----------------------------------------------------------------------------- depth range


def test_depth_range_separates_formats(results):
    """At near 1e-3 unorm16's step (Δz·z²/n ≈ 0.5/65535·z²/1e-3, ≈ 0.19 m at the floor)
    dwarfs a 1-texel margin: reported unbounded; float32 and unorm24 stay bounded with
    no unsafe pixel; the technique's own fit keeps unorm16 bounded too."""
    for fmt in ("float32", "unorm24"):
        for far in sd.FARS_QUICK:
            r = by_case(results, sd.GROUP_DEPTH, f"{fmt} near=0.001 far={far:g}")
            assert r.limit is not None and r.numbers["unsafe_share"] == 0.0
            assert r.numbers["depth_error_max_m"] < r.numbers["margin_min_m"]
    r16 = by_case(results, sd.GROUP_DEPTH, "unorm16 near=0.001 far=10")
    assert r16.limit is None and r16.numbers["unsafe_share"] > sd.UNSAFE_REPORT_ONLY
    assert r16.numbers["depth_error_max_m"] > 10 * r16.numbers["margin_min_m"]
    assert r16.value > 10 * ssc.SLACK  # and the acne shows: about half the depths round down
    fitted = by_case(results, sd.GROUP_DEPTH, "unorm16 fitted")
    assert fitted.limit is not None and fitted.numbers["light_near"] > 100 * sd.NEAR


def test_depth_range_no_bias_acne_is_reported(results):
    """Without bias, a plane shows self-shadowing in every format (the geometric acne the
    normal offset removes)."""
    for r in results:
        if r.group == sd.GROUP_DEPTH:
            assert r.numbers["acne_rate_no_bias"] > 0.0


def test_depth_range_bound_breaks_with_the_wrong_precision_model(ctx):
    """unorm16 at near 1e-3 judged by float32's precision: the bound claims no acne and
    the measurement breaks it — the suite sees precision acne when it is there."""
    got = sd.depth_range_cases(ctx, formats=("unorm16",), fars=(1e1,), model_format="float32")
    forced = [r for r in got if "fitted" not in r.case]
    assert len(forced) == 1 and not forced[0].holds
    assert forced[0].value > forced[0].limit


def test_forced_light_planes_reach_the_projection():
    """light_near / light_far (the shadow_map params this suite added) are the planes of
    the spot's perspective map, read back from its view_proj; 0 keeps the fit."""
    scene = sd.spot_scene(32)
    log = PassLog()
    v = prepare(scene, log, 1)
    fb, vis = camera_pass(v, log)
    s = surface(v, vis, "phong", log)
    forced = shadow_map.render_depth(v.geo, scene, 0, 64, receivers=s.position, light_near=1e-3, light_far=1e5)
    near, far = sd.map_frustum(forced)
    assert near == pytest.approx(1e-3, rel=1e-6) and far == pytest.approx(1e5, rel=1e-6)
    fitted = shadow_map.render_depth(v.geo, scene, 0, 64, receivers=s.position)
    assert sd.map_frustum(fitted)[0] > 1e-3
    np.testing.assert_allclose(sd.map_axis(fitted), scene.lights[0].direction, atol=1e-12)
    with pytest.raises(TechniqueError):
        shadow_map.render_depth(v.geo, scene, 0, 64, light_near=2.0, light_far=1.0)
    assert {"light_near", "light_far"} <= set(shadow_map.DEPTH_KEYS)
    frame = render(scene, "shadow_map", {"light_near": 1e-3, "light_far": 10.0, "resolution": 64})
    assert "near 0.001, far 10" in " ".join(p["reason"] for p in frame.passes)


def test_depth_model_margin_is_positive_for_one_texel():
    """With k = 1 the margin texel·z/(dist·cosθ)·(1 − sinφ/√2) is > 0 for any plane
    (sinφ ≤ 1); with k = 0 it is ≤ 0, so no bias is never 'safe'."""
    rng = np.random.default_rng(7)
    light = np.array([0.0, 5.0, 0.0])
    axis = np.array([0.0, -1.0, 0.0])
    pos = np.c_[rng.uniform(-3, 3, 500), rng.uniform(-2, 2, 500), rng.uniform(-3, 3, 500)]
    nrm = rng.normal(size=(500, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    _, _, margin = sd.depth_model(pos, nrm, light, axis, 2 / 512, 1.0, 10.0, "float32", 1.0)
    assert np.all(margin > 0)
    _, _, margin0 = sd.depth_model(pos, nrm, light, axis, 2 / 512, 1.0, 10.0, "float32", 0.0)
    assert np.all(margin0 <= 0)
    # The error scales as 1/near and is nearly independent of far once far >> near.
    e1 = sd.depth_model(pos, nrm, light, axis, 2 / 512, 1e-3, 1e1, "unorm16", 1.0)[1]
    e2 = sd.depth_model(pos, nrm, light, axis, 2 / 512, 1e-2, 1e1, "unorm16", 1.0)[1]
    e3 = sd.depth_model(pos, nrm, light, axis, 2 / 512, 1e-3, 1e5, "unorm16", 1.0)[1]
    np.testing.assert_allclose(e1 / e2, 10 * (1e1 - 1e-3) / (1e1 - 1e-2), rtol=1e-9)
    np.testing.assert_allclose(e3 / e1, (1 - 1e-3 / 1e5) / (1 - 1e-3 / 1e1), rtol=1e-9)


# ----------------------------------------------------------------------------- camera depth


def test_camera_z_fighting_appears_only_with_the_tiny_near_plane(results):
    own = by_case(results, sd.GROUP_CAMERA, "float32 camera near=0.1 far=100,")
    assert own.value == 0.0 and own.numbers["predicted"] == 0.0
    tiny = [r for r in results if r.group == sd.GROUP_CAMERA and "near=0.001" in r.case]
    assert tiny and all(r.numbers["decal_pixels"] > 0 for r in tiny)
    assert any(r.value > sd.Z_FIGHT_TOLERANCE for r in tiny)


def test_camera_bound_breaks_with_a_float64_depth_model(ctx):
    """Predicting with float64 depth says no z-fighting; the float32 buffer fights."""
    got = sd.camera_depth_cases(ctx, fars=(1e1,), dtype=np.float64)
    tiny = [r for r in got if "near=0.001" in r.case]
    assert len(tiny) == 1 and not tiny[0].holds
    assert tiny[0].numbers["predicted"] == 0.0 and tiny[0].value > sd.Z_FIGHT_TOLERANCE


def test_decal_sits_exactly_where_the_prediction_puts_it():
    scene = sd.decal_scene(16, 1e-3, 10.0)
    decal = scene.objects[-1]
    np.testing.assert_allclose(decal.mesh.positions[:, 1], sd.DECAL_HEIGHT)
    assert scene.camera.near == 1e-3 and scene.camera.far == 10.0
    view, proj = camera_matrices(scene.camera)
    assert proj[2, 3] == pytest.approx(2 * 10.0 * 1e-3 / (1e-3 - 10.0))


# ----------------------------------------------------------------------------- grazing light


def test_grazing_light_directions(ctx):
    for angle in ss.GRAZING_ANGLES:
        d = np.asarray(ss.grazing_scene(16, angle).lights[0].direction)
        assert np.linalg.norm(d) == pytest.approx(1.0)
        assert -d[1] == pytest.approx(math.cos(math.radians(angle)), abs=1e-15)


def test_grazing_slope_scaled_biases_beat_no_bias(results):
    """At every angle the slope-scaled kinds are bounded and far below no bias."""
    for angle in ss.GRAZING_ANGLES_QUICK:
        none = by_case(results, ss.GROUP_GRAZING, f"{angle:g}° from the normal, no bias")
        assert none.limit is None and none.value > 10 * ssc.SLACK
        for kind in ss.SLOPE_SCALED:
            r = by_case(results, ss.GROUP_GRAZING, f"{angle:g}° from the normal, {kind}")
            assert r.limit == ssc.SLACK and r.value < none.value
    for r in results:  # leaking is reported with every grazing case (NaN: no shadow outside the band)
        if r.group == ss.GROUP_GRAZING:
            assert {"acne_rate", "leak_rate", "edge_error"} <= set(r.numbers)


# ----------------------------------------------------------------------------- planar


def test_planar_true_shadow_is_measured(results):
    above = by_case(results, ss.GROUP_PLANAR, "light just above")
    assert above.numbers["leak_pixels"] > 0 and above.numbers["acne_pixels"] > 0
    for needle in ("light on the plane", "light just below"):
        r = by_case(results, ss.GROUP_PLANAR, needle)
        assert r.numbers["acne_pixels"] == 0  # the floor does not face the light: no valid pixel


def test_planar_bound_breaks_without_false_shadow_clipping(ctx):
    """clip_false=false draws the box's parts behind the floor: a false shadow between
    the light and the box, which the bound catches."""
    got = ss.planar_cases(ctx, clip_false=False, heights={"just above": 1e-3})
    assert len(got) == 1 and not got[0].holds
    assert got[0].numbers["acne_rate"] > ss.PLANAR_LIMIT


def test_planar_scene_has_geometry_behind_the_receiver():
    scene = ss.planar_scene(16, 1e-3)
    box = scene.objects[1].mesh.positions
    assert box[:, 1].min() < 0.0 < box[:, 1].max()
    assert scene.lights[0].position[1] == 1e-3


# ----------------------------------------------------------------------------- shadow volumes


def test_eye_is_exactly_on_the_side_plane():
    """The plane through the light (0, 6, 0) and the slab's top edge x = 1, y = 3 is
    3x + y = 6; the eye satisfies it exactly in floating point."""
    scene = ss.side_plane_scene(16)
    x, y, _ = scene.camera.origin
    assert 3.0 * x + y == 6.0
    slab = scene.objects[1].mesh.positions
    assert slab[:, 0].max() == 1.0 and slab[:, 1].max() == 3.0
    lx, ly, _ = scene.lights[0].position
    assert 3.0 * lx + ly == 6.0


def test_zpass_is_wrong_inside_the_volume_and_zfail_is_not(results):
    """The z-fail bound applied to z-pass inside the volume breaks: z-pass counts from
    the eye, which is already in shadow."""
    label = "eye inside a volume"
    zpass = by_case(results, ss.GROUP_VOLUME, f"{label} (eye_in_shadow), mode=zpass")
    assert zpass.holds and zpass.value >= ss.ZPASS_MIN_ERROR > ss.SV_LIMIT
    for mode in ("zfail", "auto"):
        r = by_case(results, ss.GROUP_VOLUME, f"{label} (eye_in_shadow), mode={mode}")
        assert r.value <= ss.SV_LIMIT and r.numbers["pixels"] > 0
