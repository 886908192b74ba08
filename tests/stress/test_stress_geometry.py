"""The geometry / environment-map / mirror half of `penumbra stress` (harness.stress_geometry):
every case is well-formed and holds on the current code (quick mode), and each kind of
bound breaks when fed a deliberately broken lookup, rasterizer or renderer."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import scenes
from harness import stress_env as se
from harness import stress_geometry as sg
from harness import stress_geometry_common as sgc
from harness import stress_triangles as st
from harness.cache import ReferenceCache
from harness.stress import StressContext, StressResult
from rasterizer import render
from rasterizer.geometry import camera_matrices
from rasterizer.pipeline import draw
from rasterizer.techniques import cubemap, spheremap

GROUPS = {"sphere map", "cube map", "offset/scale", "degenerate triangles", "mirrors"}


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


@pytest.fixture(scope="module")
def ctx(mi, tmp_path_factory):
    return StressContext(mi, ReferenceCache(tmp_path_factory.mktemp("stress") / "cache"), quick=True, size=128)


@pytest.fixture(scope="module")
def quick_results(ctx):
    return sg.run(ctx)


def offline_ctx(quick=True):
    """A context for the cases that need no Mitsuba (lookups, draws, edge-on render)."""
    return StressContext(None, None, quick=quick, size=48)


# ----------------------------------------------------------------------------- the whole group


@pytest.mark.mitsuba
def test_quick_run_is_well_formed_and_every_case_holds(quick_results):
    assert {r.group for r in quick_results} == GROUPS
    keys = [(r.group, r.case) for r in quick_results]
    assert len(keys) == len(set(keys)), "case names must be unique within a group"
    for r in quick_results:
        assert isinstance(r, StressResult)
        assert r.bound and r.case
        assert math.isfinite(r.value), r
        assert r.limit is None or math.isfinite(r.limit)
        assert all(isinstance(v, (int, float, str)) for v in r.numbers.values()), r.numbers
        json.dumps(r.as_record(), allow_nan=False)
        assert r.holds, f"{r.group} / {r.case}: {r.bound}, value {r.value}, numbers {r.numbers}"


@pytest.mark.mitsuba
def test_quality_bounds_state_their_limit_and_losses_state_their_value(quick_results):
    for r in quick_results:
        if r.bound.startswith("loss reported"):
            assert r.limit is None and r.value >= 0  # reported with a value
        else:
            assert r.limit is not None and r.value <= r.limit, r


@pytest.mark.mitsuba
def test_transformed_scenes_render_the_same_image(ctx):
    """transform_scene is a similarity that keeps image radiance (intensity × s²):
    the forward image differs from the origin's only by float rounding."""
    base = scenes.load("box_on_plane", width=32, height=32)
    ref = render(base, "forward", {}, "phong").color
    for _, s, offset in sg.TRANSFORMS:
        moved = render(sg.transform_scene(base, s, offset), "forward", {}, "phong").color
        np.testing.assert_allclose(moved, ref, rtol=1e-4, atol=1e-6)


# ----------------------------------------------------------------------------- bounds can break


def _sphere_inputs():
    scene = scenes.load("env_mirrors", width=16, height=16)
    return scene.environment.image, camera_matrices(scene.camera)[0]


def unclamped_sphere_lookup(smap, r_eye):
    """GL_SPHERE_MAP without the m ≥ EPS guard: 0/0 → NaN at the singular direction."""
    r = np.asarray(r_eye, np.float64)
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    m = 2.0 * np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2 + (r[..., 2] + 1.0) ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        s, t = r[..., 0] / m + 0.5, r[..., 1] / m + 0.5
    bad = ~(np.isfinite(s) & np.isfinite(t))
    out = spheremap.bilinear(smap.image, np.where(bad, 0.5, s), np.where(bad, 0.5, t))
    out[bad] = np.nan
    return out


def test_sphere_map_cases_hold_and_break_without_the_singular_guard():
    image, view = _sphere_inputs()
    good = se.sphere_map_lookup_cases(image, view, 64)
    assert all(r.holds for r in good)
    broken = se.sphere_map_lookup_cases(image, view, 64, lookup=unclamped_sphere_lookup)
    assert [r.holds for r in broken] == [False, False, False]
    assert broken[0].value >= 3 * se.N_AZIMUTH  # θ = 0 at every azimuth: NaN in all 3 channels


def test_near_singular_directions_are_at_the_stated_angles():
    d = se.near_singular_directions()
    assert d.shape == (len(se.SPHERE_ANGLES), se.N_AZIMUTH, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, rtol=1e-15)
    angle = np.arctan2(np.hypot(d[..., 0], d[..., 1]), -d[..., 2])
    np.testing.assert_allclose(angle, np.broadcast_to(np.array(se.SPHERE_ANGLES)[:, None], angle.shape),
                               rtol=1e-9, atol=1e-20)
    _, _, singular = spheremap.sphere_coords(d)
    assert not singular[: len(se.NEIGHBOURHOOD)].any() and singular[len(se.NEIGHBOURHOOD):].all()


def per_face_constant(n=16):
    """(6, n, n, 3) faces whose value is the face index: any crack is a jump of ≥ 1."""
    return np.broadcast_to(np.arange(6, dtype=np.float32)[:, None, None, None], (6, n, n, 3)).copy()


def clamped_cube_lookup(faces, directions):
    """Cube map lookup *without* seamless filtering: bilinear clamped to each face's
    edge (GL before ARB_seamless_cube_map) — cracks at seams."""
    face, s, t = cubemap.face_st(directions)
    out = np.empty(np.shape(directions)[:-1] + (3,), np.float32)
    for f in range(6):
        sel = face == f
        out[sel] = spheremap.bilinear(faces[f], s[sel], t[sel])
    return out


def test_seam_directions_are_exact_ties():
    d, across = se.seam_directions()
    a = np.sort(np.abs(d), axis=1)
    assert np.all(a[:, 2] == a[:, 1]) and np.all(a[:, 1] >= a[:, 0])
    assert np.count_nonzero(np.all(a == a[:, :1], axis=1)) == 8  # the corners
    np.testing.assert_allclose(np.abs(np.einsum("kc,kc->k", d, across)), 0.0, atol=1e-15)


def test_cube_map_cases_hold_seamless_and_break_clamped():
    faces = per_face_constant()
    good = se.cube_map_lookup_cases(faces)
    assert all(r.holds for r in good)
    broken = {r.case: r for r in se.cube_map_lookup_cases(faces, lookup=clamped_cube_lookup)}
    crack = next(r for case, r in broken.items() if "either side" in case)
    assert not crack.holds and crack.value >= 0.5  # half a face step at least


def duplicating_draw(fb, positions, triangles, view_proj, state, **kw):
    """A rasterizer that draws the first triangle twice (double coverage)."""
    return draw(fb, positions, np.concatenate([triangles, triangles[:1]]), view_proj, state, **kw)


def nan_draw(fb, positions, triangles, view_proj, state, **kw):
    """A rasterizer whose barycentrics come back NaN."""
    vis = draw(fb, positions, triangles, view_proj, state, **kw)
    vis.bary[vis.tri >= 0] = np.nan
    return vis


def crashing_draw(*args, **kw):
    raise ZeroDivisionError("division by zero area")


def test_degenerate_cases_hold_and_break_with_a_broken_rasterizer():
    good = st.degenerate_cases(offline_ctx())
    assert all(r.holds for r in good)
    for drawer in (duplicating_draw, nan_draw):
        broken = st.degenerate_cases(offline_ctx(), drawer=drawer)
        assert not broken[0].holds, drawer.__name__


def test_a_crash_in_the_wall_draw_is_a_broken_bound_not_a_traceback():
    calls = []

    def crash_once(*args, **kw):
        if not calls:
            calls.append(1)
            return crashing_draw()
        return draw(*args, **kw)

    results = st.degenerate_cases(offline_ctx(), drawer=crash_once)
    assert not results[0].holds and "ZeroDivisionError" in results[0].numbers["error"]


def test_tiled_wall_really_holds_slivers_zero_area_and_huge_triangles():
    pos, tris = st.tiled_wall(-5.0, 1.5)
    areas = st._areas(pos, tris)
    assert np.count_nonzero(areas == 0) >= 8  # zero-area and duplicate-vertex triangles
    p = pos[tris]
    widths = 2 * areas / np.max(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2), axis=1)
    assert np.count_nonzero((widths > 0) & (widths < 2e-7)) == 4  # the 1e-7-wide slivers
    assert np.abs(pos).max() == 1e6


def test_edge_on_mirror_holds_and_breaks_with_a_nan_renderer():
    good = sg.edge_on_mirror_case(offline_ctx())
    assert all(r.holds for r in good) and all(r.value == 0 for r in good)

    def nan_render(scene, technique, params, shading):
        frame = render(scene, technique, params, shading)
        return dataclasses.replace(frame, color=np.full_like(frame.color, np.nan))

    assert not any(r.holds for r in sg.edge_on_mirror_case(offline_ctx(), renderer=nan_render))


@pytest.mark.mitsuba
def test_offset_bound_breaks_when_the_transformed_shadow_is_wrong(ctx, quick_results):
    def far_means_dark(scene, technique, params, shading):
        frame = render(scene, technique, params, shading)
        if np.abs(scene.camera.origin).max() > 1e4:  # only the +1e5 scene
            return dataclasses.replace(frame, shadow=np.zeros_like(frame.shadow))
        return frame

    results = {r.case: r for r in sg.offset_scale_cases(ctx, renderer=far_means_dark, transforms=sg.TRANSFORMS[:2])}
    assert not results["shadow_map offset +1e5"].holds
    assert results["shadow_map offset +1e5"].numbers["moved_acne_rate"] == 1.0
    assert results["shadow_map scale 1e-4"].holds


def test_a_nan_value_never_holds():
    r = sgc.result("g", "c", "x ≤ 1", float("nan"), 1.0, True)
    assert not r.holds and r.as_record()["value"] is None
