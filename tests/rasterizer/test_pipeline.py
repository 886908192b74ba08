"""The raster pipeline: coverage, depth, clipping, stencil, culling, depth test, offset."""
from __future__ import annotations

import numpy as np
import pytest

from rasterizer import transforms
from rasterizer.framebuffer import Framebuffer
from rasterizer.pipeline import draw
from rasterizer.state import (
    Cull, DepthState, Func, PipelineState, PolygonOffset, StencilFace, StencilOp, StencilState, Viewport,
)

W = H = 64
NO_DEPTH = DepthState(test=False, write=False)


def pixel_ndc(w=W, h=H):
    """NDC (x, y) of every pixel centre, each (H, W)."""
    x = (np.arange(w) + 0.5) / w * 2 - 1
    y = 1 - (np.arange(h) + 0.5) / h * 2
    return np.meshgrid(x, y)


def quad(z=0.0, extent=1.5):
    """A screen-covering CCW quad at NDC depth z (identity view-projection)."""
    e = extent
    pos = np.array([[-e, -e, z], [e, -e, z], [e, e, z], [-e, e, z]], float)
    return pos, np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def jittered_grid(n, rng, extent=1.2):
    xs = np.linspace(-extent, extent, n + 1)
    x, y = np.meshgrid(xs, xs)
    step = xs[1] - xs[0]
    x = x + rng.uniform(-0.35, 0.35, x.shape) * step
    y = y + rng.uniform(-0.35, 0.35, y.shape) * step
    pos = np.stack([x.ravel(), y.ravel(), rng.uniform(-0.5, 0.5, x.size)], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    # Alternate the diagonal so both orientations of shared edges occur.
    flip = (np.arange(len(a)) % 2).astype(bool)
    t1 = np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(flip[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    return pos, np.concatenate([t1, t2]).astype(np.int32)


COUNT = StencilState.both(StencilFace(dppass=StencilOp.INCR))


# --- coverage ----------------------------------------------------------------------


@pytest.mark.parametrize("size", [(64, 64), (200, 120)])
def test_jittered_grid_covers_every_pixel_exactly_once(size):
    rng = np.random.default_rng(7)
    pos, tris = jittered_grid(72, rng)  # 10 368 triangles
    assert len(tris) >= 10_000
    # Random positive w per vertex: same NDC positions, different rounding in the divide.
    w = rng.uniform(0.5, 3.0, len(pos))[:, None]
    clip = np.concatenate([pos * w, w], axis=1)
    fb = Framebuffer.create(*size)
    draw(fb, clip, tris, np.eye(4), PipelineState(depth=NO_DEPTH, cull=Cull.NONE, stencil=COUNT))
    assert fb.stencil.min() == 1 and fb.stencil.max() == 1


def test_triangle_fan_on_a_pixel_centre_covers_it_once():
    # Eight triangles meeting at the exact centre of pixel (20, 30), edges through
    # other pixel centres too (axis-aligned and diagonal spokes).
    cx, cy = (30 + 0.5) / W * 2 - 1, 1 - (20 + 0.5) / H * 2
    angles = np.arange(8) * np.pi / 4
    ring = np.stack([cx + 2 * np.cos(angles), cy + 2 * np.sin(angles), np.zeros(8)], axis=1)
    pos = np.concatenate([[[cx, cy, 0.0]], ring])
    tris = np.array([[0, 1 + k, 1 + (k + 1) % 8] for k in range(8)], np.int32)
    fb = Framebuffer.create(W, H)
    draw(fb, pos, tris, np.eye(4), PipelineState(depth=NO_DEPTH, cull=Cull.NONE, stencil=COUNT))
    assert np.all(fb.stencil == 1)


def test_viewport_limits_drawing():
    fb = Framebuffer.create(W, H)
    pos, tris = quad()
    draw(fb, pos, tris, np.eye(4), PipelineState(depth=NO_DEPTH, stencil=COUNT, viewport=Viewport(8, 4, 20, 30)))
    expected = np.zeros((H, W), np.uint8)
    expected[4:34, 8:28] = 1
    np.testing.assert_array_equal(fb.stencil, expected)


# --- depth and clipping ------------------------------------------------------------


def camera(near=0.5, far=20.0, fov=60.0):
    view = transforms.look_at((0.3, 0.2, 0.0), (0.3, 0.2, -1.0), (0, 1, 0))
    proj = transforms.perspective(fov, W / H, near, far)
    return view, proj, near, far, fov


def ray_dirs(fov, w=W, h=H):
    """Eye-space directions (H, W, 3) through the pixel centres, z = −1."""
    x, y = pixel_ndc(w, h)
    t = np.tan(np.radians(fov) / 2)
    return np.stack([x * t * w / h, y * t, -np.ones_like(x)], axis=-1)


def window_depth(proj, z_eye):
    clip = proj @ np.stack([np.zeros_like(z_eye), np.zeros_like(z_eye), z_eye, np.ones_like(z_eye)]).reshape(4, -1)
    return (clip[2] / clip[3] * 0.5 + 0.5).reshape(z_eye.shape)


def test_depth_of_a_facing_plane_is_analytic():
    view, proj, *_ = camera()
    d = 3.7
    pos = np.array([[-20, -20, -d], [20, -20, -d], [20, 20, -d], [-20, 20, -d]], float)
    pos[:, :2] += [0.3, 0.2]
    fb = Framebuffer.create(W, H)
    draw(fb, pos, np.array([[0, 1, 2], [0, 2, 3]]), proj @ view, PipelineState())
    expected = window_depth(proj, np.full((H, W), -d))
    np.testing.assert_allclose(fb.depth, expected, rtol=0, atol=1e-7)


def test_depth_and_position_of_a_tilted_plane_match_ray_casting():
    view, proj, near, far, fov = camera()
    # Plane through (0.3, −1, −4) with normal (0, 0.8, 0.6) in world space (eye = world
    # shifted by (0.3, 0.2, 0)): big enough to be cut by the guard band.
    n = np.array([0.0, 0.8, 0.6])
    p0 = np.array([0.3, -1.0, -4.0])
    u = np.cross(n, [1.0, 0, 0])
    v = np.cross(n, u)
    corners = np.array([p0 + 50 * (su * u + sv * v) for su, sv in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    tris = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    if np.dot(np.cross(corners[1] - corners[0], corners[2] - corners[0]), n) < 0:
        tris = tris[:, ::-1].copy()
    fb = Framebuffer.create(W, H)
    vis = draw(fb, corners, tris, proj @ view, PipelineState(cull=Cull.NONE))
    # Ray casting from the eye through each pixel centre.
    eye = np.array([0.3, 0.2, 0.0])
    dirs = ray_dirs(fov)
    t = np.dot(p0 - eye, n) / (dirs @ n)
    hit = eye + t[..., None] * dirs
    z_eye = -t  # eye-space z of the hit (dirs have z = −1)
    covered = (t > 0) & (z_eye <= -near) & (z_eye >= -far)
    np.testing.assert_array_equal(vis.mask, covered)
    np.testing.assert_allclose(fb.depth[covered], window_depth(proj, z_eye)[covered], atol=2e-7)
    # Perspective-correct barycentrics reproduce the hit point.
    b1, b2 = vis.bary[..., 0].astype(float), vis.bary[..., 1].astype(float)
    tri = tris[vis.tri]
    interp = ((1 - b1 - b2)[..., None] * corners[tri[..., 0]] + b1[..., None] * corners[tri[..., 1]]
              + b2[..., None] * corners[tri[..., 2]])
    np.testing.assert_allclose(interp[covered], hit[covered], atol=1e-5)


def test_triangle_crossing_the_near_plane_is_clipped_exactly():
    view, proj, near, far, fov = camera(near=1.0)
    eye = np.array([0.3, 0.2, 0.0])
    # A floor triangle from behind the eye to far ahead, 0.7 below the eye.
    tri_w = np.array([[-3.0, -0.5, 2.0], [3.6, -0.5, 2.0], [0.3, -0.5, -12.0]])
    fb = Framebuffer.create(W, H)
    vis = draw(fb, tri_w, np.array([[0, 1, 2]]), proj @ view, PipelineState(cull=Cull.NONE))
    dirs = ray_dirs(fov)
    t = (-0.5 - eye[1]) / dirs[..., 1]
    hit = eye + t[..., None] * dirs
    # Inside the triangle (2D test in xz) and in front of the near plane.
    a, b, c = tri_w[:, [0, 2]]
    p = hit[..., [0, 2]]

    def side(p0, p1):
        return (p1[0] - p0[0]) * (p[..., 1] - p0[1]) - (p1[1] - p0[1]) * (p[..., 0] - p0[0])

    s = np.stack([side(a, b), side(b, c), side(c, a)])
    inside = (np.all(s > 0, axis=0) | np.all(s < 0, axis=0)) & (t > 0) & (-t <= -near)
    assert inside.sum() > 500  # the triangle fills the lower part of the view
    np.testing.assert_array_equal(vis.mask, inside)
    np.testing.assert_allclose(fb.depth[inside], window_depth(proj, -t)[inside], atol=2e-7)
    # Barycentrics of clipped pieces refer to the original triangle.
    b1, b2 = vis.bary[..., 0].astype(float), vis.bary[..., 1].astype(float)
    interp = (1 - b1 - b2)[..., None] * tri_w[0] + b1[..., None] * tri_w[1] + b2[..., None] * tri_w[2]
    np.testing.assert_allclose(interp[inside], hit[inside], atol=1e-3)


@pytest.mark.parametrize("plane", [(1.0, 0.0, 0.0, -0.3), (-0.6, 0.8, 0.0, 0.1), (0.0, 1.0, 0.0, 0.0)])
def test_user_clip_plane_removes_exactly_the_half_space(plane):
    view, proj, near, far, fov = camera()
    d = 5.0
    pos = np.array([[-20, -20, -d], [20, -20, -d], [20, 20, -d], [-20, 20, -d]], float)
    fb = Framebuffer.create(W, H)
    vis = draw(fb, pos, np.array([[0, 1, 2], [0, 2, 3]]), proj @ view, PipelineState(clip_planes=(plane,)))
    eye = np.array([0.3, 0.2, 0.0])
    hit = eye + d * ray_dirs(fov)
    dist = hit @ np.asarray(plane[:3]) + plane[3]
    assert np.abs(dist).min() > 1e-6  # no pixel centre lies on the plane
    np.testing.assert_array_equal(vis.mask, dist >= 0)


def test_two_clip_planes_keep_the_intersection():
    view, proj, near, far, fov = camera()
    pos = np.array([[-20, -20, -5], [20, -20, -5], [20, 20, -5], [-20, 20, -5]], float)
    planes = ((1.0, 0.0, 0.0, -0.3), (0.0, -1.0, 0.0, 0.7))
    fb = Framebuffer.create(W, H)
    vis = draw(fb, pos, np.array([[0, 1, 2], [0, 2, 3]]), proj @ view, PipelineState(clip_planes=planes))
    hit = np.array([0.3, 0.2, 0.0]) + 5.0 * ray_dirs(fov)
    keep = (hit[..., 0] - 0.3 >= 0) & (-hit[..., 1] + 0.7 >= 0)
    np.testing.assert_array_equal(vis.mask, keep)


# --- stencil -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "op, before, ref, after",
    [
        (StencilOp.KEEP, 7, 3, 7),
        (StencilOp.ZERO, 7, 3, 0),
        (StencilOp.REPLACE, 7, 3, 3),
        (StencilOp.INCR, 7, 0, 8),
        (StencilOp.INCR, 255, 0, 255),
        (StencilOp.DECR, 7, 0, 6),
        (StencilOp.DECR, 0, 0, 0),
        (StencilOp.INVERT, 0b00000101, 0, 0b11111010),
        (StencilOp.INCR_WRAP, 255, 0, 0),
        (StencilOp.INCR_WRAP, 7, 0, 8),
        (StencilOp.DECR_WRAP, 0, 0, 255),
        (StencilOp.DECR_WRAP, 7, 0, 6),
    ],
)
@pytest.mark.parametrize("when", ["sfail", "dpfail", "dppass"])
def test_stencil_ops(op, before, ref, after, when):
    fb = Framebuffer.create(8, 8)
    fb.clear(stencil=before, depth=0.25)
    pos, tris = quad(z=0.0)  # window depth 0.5
    # Arrange for exactly `when` to happen: stencil NEVER → sfail; depth fails (0.5 vs
    # 0.25 with LESS) → dpfail; depth ALWAYS → dppass.
    func = Func.NEVER if when == "sfail" else Func.ALWAYS
    depth = DepthState(func=Func.ALWAYS if when == "dppass" else Func.LESS)
    face = StencilFace(func=func, ref=ref, **{"sfail": StencilOp.KEEP, "dpfail": StencilOp.KEEP,
                                               "dppass": StencilOp.KEEP, when: op})
    draw(fb, pos, tris, np.eye(4), PipelineState(depth=depth, stencil=StencilState.both(face)))
    assert np.all(fb.stencil == after)


def test_stencil_write_mask_keeps_masked_bits():
    fb = Framebuffer.create(8, 8)
    fb.clear(stencil=0b10100000)
    pos, tris = quad()
    face = StencilFace(ref=0b00001111, write_mask=0b00111100, dppass=StencilOp.REPLACE)
    draw(fb, pos, tris, np.eye(4), PipelineState(depth=NO_DEPTH, stencil=StencilState.both(face)))
    assert np.all(fb.stencil == 0b10001100)


@pytest.mark.parametrize(
    "func, ref, stored, passes",
    [
        (Func.NEVER, 1, 1, False), (Func.ALWAYS, 1, 2, True),
        (Func.LESS, 1, 2, True), (Func.LESS, 2, 2, False),
        (Func.LEQUAL, 2, 2, True), (Func.LEQUAL, 3, 2, False),
        (Func.EQUAL, 2, 2, True), (Func.EQUAL, 1, 2, False),
        (Func.NOTEQUAL, 1, 2, True), (Func.NOTEQUAL, 2, 2, False),
        (Func.GREATER, 3, 2, True), (Func.GREATER, 2, 2, False),
        (Func.GEQUAL, 2, 2, True), (Func.GEQUAL, 1, 2, False),
    ],
)
def test_stencil_funcs_compare_ref_with_stored(func, ref, stored, passes):
    fb = Framebuffer.create(8, 8)
    fb.clear(stencil=stored)
    pos, tris = quad()
    face = StencilFace(func=func, ref=ref, sfail=StencilOp.ZERO, dppass=StencilOp.INVERT)
    draw(fb, pos, tris, np.eye(4), PipelineState(depth=NO_DEPTH, stencil=StencilState.both(face)))
    assert np.all(fb.stencil == ((~stored) & 0xFF if passes else 0))


def test_stencil_read_mask_applies_to_ref_and_stored():
    fb = Framebuffer.create(8, 8)
    fb.clear(stencil=0b11110010)
    pos, tris = quad()
    face = StencilFace(func=Func.EQUAL, ref=0b00000010, read_mask=0b00001111, dppass=StencilOp.ZERO)
    draw(fb, pos, tris, np.eye(4), PipelineState(depth=NO_DEPTH, stencil=StencilState.both(face)))
    assert np.all(fb.stencil == 0)


def two_facings():
    """A CCW (front) triangle on the left half and a CW (back) one on the right."""
    pos = np.array([[-1.0, -1, 0], [-0.1, -1, 0], [-0.1, 1, 0], [0.1, -1, 0], [0.1, 1, 0], [1.0, -1, 0]])
    return pos, np.array([[0, 1, 2], [3, 4, 5]], np.int32)


def test_two_sided_stencil_uses_the_face_of_each_triangle():
    fb = Framebuffer.create(W, H)
    fb.clear(stencil=10)
    pos, tris = two_facings()
    st = StencilState(True, StencilFace(dppass=StencilOp.INCR), StencilFace(dppass=StencilOp.DECR))
    draw(fb, pos, tris, np.eye(4), PipelineState(depth=NO_DEPTH, cull=Cull.NONE, stencil=st))
    x, _ = pixel_ndc()
    values = set(np.unique(fb.stencil[x < -0.1]))
    assert values == {10, 11}
    assert set(np.unique(fb.stencil[x > 0.1])) == {10, 9}


@pytest.mark.parametrize(
    "cull, front_ccw, left, right",
    [
        (Cull.NONE, True, True, True),
        (Cull.BACK, True, True, False),
        (Cull.FRONT, True, False, True),
        (Cull.BACK, False, False, True),
        (Cull.FRONT, False, True, False),
    ],
)
def test_cull_modes(cull, front_ccw, left, right):
    fb = Framebuffer.create(W, H)
    pos, tris = two_facings()
    vis = draw(fb, pos, tris, np.eye(4), PipelineState(cull=cull, front_ccw=front_ccw))
    assert (vis.tri == 0).any() == left
    assert (vis.tri == 1).any() == right


# --- depth test and polygon offset -------------------------------------------------


@pytest.mark.parametrize(
    "func, stored, passes",
    [
        (Func.NEVER, 0.7, False), (Func.ALWAYS, 0.3, True),
        (Func.LESS, 0.7, True), (Func.LESS, 0.5, False),
        (Func.LEQUAL, 0.5, True), (Func.LEQUAL, 0.3, False),
        (Func.EQUAL, 0.5, True), (Func.EQUAL, 0.7, False),
        (Func.GREATER, 0.3, True), (Func.GREATER, 0.5, False),
        (Func.NOTEQUAL, 0.7, True), (Func.NOTEQUAL, 0.5, False),
        (Func.GEQUAL, 0.5, True), (Func.GEQUAL, 0.7, False),
    ],
)
def test_depth_funcs(func, stored, passes):
    fb = Framebuffer.create(8, 8)
    fb.clear(depth=stored)
    pos, tris = quad(z=0.0)  # window depth exactly 0.5
    vis = draw(fb, pos, tris, np.eye(4), PipelineState(depth=DepthState(func=func)))
    assert vis.mask.all() == passes and vis.mask.any() == passes
    assert np.all(fb.depth == (np.float32(0.5) if passes else np.float32(stored)))


def test_depth_write_off_and_depth_test_off_leave_depth_alone():
    pos, tris = quad(z=0.0)
    for depth in (DepthState(write=False), DepthState(test=False, write=True)):
        fb = Framebuffer.create(8, 8)
        fb.clear(depth=0.9)
        vis = draw(fb, pos, tris, np.eye(4), PipelineState(depth=depth))
        assert vis.mask.all()
        assert np.all(fb.depth == np.float32(0.9))


def test_polygon_offset_units_move_depth_by_r():
    pos, tris = quad(z=0.0)
    base = Framebuffer.create(8, 8)
    draw(base, pos, tris, np.eye(4), PipelineState())
    off = Framebuffer.create(8, 8)
    draw(off, pos, tris, np.eye(4), PipelineState(offset=PolygonOffset(0.0, 4.0)))
    # z = 0.5 has exponent −1: r = 2^(−1 − 23).
    np.testing.assert_array_equal(off.depth.astype(np.float64) - base.depth, 4 * 2.0**-24)


def test_polygon_offset_factor_scales_the_depth_slope():
    # A plane tilted in x: window depth rises by dz per pixel.
    x, _ = pixel_ndc(32, 32)
    pos = np.array([[-1.0, -1, -0.5], [1.0, -1, 0.5], [1.0, 1, 0.5], [-1.0, 1, -0.5]])
    tris = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    dz_per_px = (0.5 - (-0.5)) * 0.5 / 32  # window depth change per pixel
    base = Framebuffer.create(32, 32)
    draw(base, pos, tris, np.eye(4), PipelineState())
    off = Framebuffer.create(32, 32)
    draw(off, pos, tris, np.eye(4), PipelineState(offset=PolygonOffset(2.0, 0.0)))
    np.testing.assert_allclose(off.depth.astype(np.float64) - base.depth, 2.0 * dz_per_px, atol=1e-7)


# --- threads -----------------------------------------------------------------------


def test_same_image_with_one_and_two_threads():
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba was started with one thread")

    from rasterizer import render
    from scenes import load

    scene = load("torus_self_shadow", width=160, height=120)
    before = numba.get_num_threads()
    frames = []
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            frames.append(render(scene, "forward", shading="phong"))
    finally:
        numba.set_num_threads(before)
    one, two = frames
    for name in ("color", "depth", "object_id", "position", "normal"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name


# --- blending and colour mask ------------------------------------------------------


@pytest.mark.parametrize(
    "mode, expected",
    [
        ("OFF", [0.5, 0.25, 1.0, 0.5]),
        ("ADD", [0.7, 0.65, 1.6, 1.5]),
        ("ALPHA", [0.5 * 0.5 + 0.2 * 0.5, 0.25 * 0.5 + 0.4 * 0.5, 1.0 * 0.5 + 0.6 * 0.5, 0.5 * 0.5 + 1.0 * 0.5]),
        ("MULTIPLY", [0.1, 0.1, 0.6, 0.5]),
    ],
)
def test_blend_modes(mode, expected):
    from rasterizer.pipeline import blend
    from rasterizer.state import Blend

    fb = Framebuffer.create(4, 4)
    fb.clear(color=(0.2, 0.4, 0.6, 1.0))
    pos, tris = quad()
    state = PipelineState(depth=NO_DEPTH, blend=Blend[mode])
    vis = draw(fb, pos, tris, np.eye(4), state)
    blend(fb, vis, np.tile([0.5, 0.25, 1.0, 0.5], (16, 1)).astype(np.float32), state)
    np.testing.assert_allclose(fb.color.reshape(-1, 4), np.tile(expected, (16, 1)), rtol=1e-6)


def test_color_mask_protects_masked_channels_and_uncovered_pixels():
    from rasterizer.pipeline import blend

    fb = Framebuffer.create(W, H)
    fb.clear(color=(0.1, 0.2, 0.3, 0.4))
    pos, tris = two_facings()
    state = PipelineState(depth=NO_DEPTH, cull=Cull.NONE, color_mask=(True, False, True, False))
    vis = draw(fb, pos, tris, np.eye(4), state)
    blend(fb, vis, np.ones((int(vis.mask.sum()), 3), np.float32), state)
    covered = fb.color[vis.mask]
    np.testing.assert_allclose(covered, np.tile([1.0, 0.2, 1.0, 0.4], (len(covered), 1)), rtol=1e-6)
    np.testing.assert_allclose(fb.color[~vis.mask], np.tile([0.1, 0.2, 0.3, 0.4], ((~vis.mask).sum(), 1)), rtol=1e-6)


def test_no_colour_writes_gives_no_visibility_but_counts_fragments():
    fb = Framebuffer.create(8, 8)
    pos, tris = quad()
    vis = draw(fb, pos, tris, np.eye(4), PipelineState(color_mask=(False,) * 4))
    assert vis.fragments == 64 and not vis.mask.any()
    assert np.all(fb.depth == np.float32(0.5))


# --- hostile geometry --------------------------------------------------------------


def test_nan_and_degenerate_triangles_draw_nothing():
    fb = Framebuffer.create(16, 16)
    pos = np.array([[np.nan, 0, 0], [1, 0, 0], [0, 1, 0],  # NaN vertex
                    [0.1, 0.1, 0], [0.1, 0.1, 0], [0.5, 0.5, 0],  # duplicate vertices
                    [-1, -1, 0], [0, 0, 0], [1, 1, 0]])  # collinear
    tris = np.arange(9, dtype=np.int32).reshape(3, 3)
    vis = draw(fb, pos, tris, np.eye(4), PipelineState(cull=Cull.NONE))
    assert vis.fragments == 0 and not vis.mask.any()


def test_huge_triangles_through_the_guard_band_stay_watertight():
    # Two triangles sharing a diagonal, with vertices a million units away.
    view, proj, *_ = camera()
    e = 1e6
    pos = np.array([[-e, -e, -5.0], [e, -e, -5.0], [e, e, -5.0], [-e, e, -5.0]])
    fb = Framebuffer.create(W, H)
    draw(fb, pos, np.array([[0, 1, 2], [0, 2, 3]]), proj @ view,
         PipelineState(depth=NO_DEPTH, cull=Cull.NONE, stencil=COUNT))
    assert np.all(fb.stencil == 1)
