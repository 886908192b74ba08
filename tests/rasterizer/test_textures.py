"""Albedo textures in the rasterizer: texel addressing, wrap modes, mip levels, the
level of detail's derivatives, trilinear blending and the shading modes' modulation;
the equirect environment lookup against the scene model's."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rasterizer import render
from rasterizer.framebuffer import Framebuffer
from rasterizer.geometry import camera_matrices, scene_geometry
from rasterizer.interpolate import Fragments
from rasterizer.pipeline import draw
from rasterizer.state import Cull, PipelineState
from rasterizer.texture_sampling import sample_albedo, sample_equirect, uv_derivatives
from rasterizer.textures import mip_levels, texture_set
from scenes import envmaps, shapes
from scenes.model import Camera, DirectionalLight, Material, Object, PointLight, Scene, Texture
from scenes.textures import checker


def _texture(image, filt="bilinear", wrap="repeat"):
    return Texture("file", np.ascontiguousarray(image, np.float32), filt, wrap)


def _sample(tex, uv, clip=None, shape=(1, 1)):
    """Sample `tex` at uv (K, 2) through one degenerate-free triangle per point whose
    three vertices carry the same uv (so every derivative is zero: level 0)."""
    k = len(uv)
    uvs = np.repeat(np.asarray(uv, np.float64), 3, axis=0)
    tri = np.arange(3 * k, dtype=np.int32).reshape(k, 3)
    positions = np.tile([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]], (k, 1))
    out, taps = sample_albedo(texture_set([tex]), np.zeros(k, np.int64), np.zeros(k, np.int64),
                              np.arange(k, dtype=np.int32), np.full((k, 2), 1 / 3, np.float32), shape, tri, uvs,
                              positions, np.eye(4) if clip is None else clip)
    assert taps.all()
    return out


def _bilinear(img, u, v, wrap=lambda i, n: i % n):
    """Reference bilinear lookup, written out: s = u·W − ½, t = (1 − v)·H − ½."""
    h, w = img.shape[:2]
    s, t = u * w - 0.5, (1 - v) * h - 0.5
    j0, i0 = int(np.floor(s)), int(np.floor(t))
    fs, ft = s - j0, t - i0
    out = np.zeros(3)
    for di, wi in ((0, 1 - ft), (1, ft)):
        for dj, wj in ((0, 1 - fs), (1, fs)):
            out += wi * wj * img[wrap(i0 + di, h), wrap(j0 + dj, w)]
    return out


def test_texel_centres_follow_the_model_convention():
    """Texel (i, j) sits at u = (j + ½)/W, v = 1 − (i + ½)/H: row 0 is the top."""
    rng = np.random.default_rng(1)
    img = rng.random((5, 7, 3))
    i, j = np.meshgrid(np.arange(5), np.arange(7), indexing="ij")
    uv = np.column_stack([((j + 0.5) / 7).ravel(), (1 - (i + 0.5) / 5).ravel()])
    for filt in ("nearest", "bilinear"):
        got = _sample(_texture(img, filt), uv)
        np.testing.assert_allclose(got, img.reshape(-1, 3), rtol=0, atol=1e-6)


@pytest.mark.parametrize("wrap,index", [
    ("repeat", lambda i, n: i % n),
    ("clamp", lambda i, n: min(max(i, 0), n - 1)),
    ("mirror", lambda i, n: (i % (2 * n)) if (i % (2 * n)) < n else 2 * n - 1 - i % (2 * n)),
])
def test_bilinear_and_wrap_modes_match_the_written_out_filter(wrap, index):
    rng = np.random.default_rng(2)
    img = rng.random((4, 6, 3)).astype(np.float32)
    uv = rng.uniform(-2.0, 3.0, (200, 2))
    got = _sample(_texture(img, "bilinear", wrap), uv)
    want = np.array([_bilinear(img.astype(np.float64), u, v, index) for u, v in uv])
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)


def test_mip_levels_are_area_means_also_for_odd_sizes():
    rng = np.random.default_rng(3)
    img = rng.random((12, 7, 3)).astype(np.float32)
    levels = mip_levels(img)
    assert [lv.shape[:2] for lv in levels] == [(12, 7), (6, 3), (3, 1), (1, 1)]
    for lv in levels:  # a box filter keeps the mean
        np.testing.assert_allclose(lv.reshape(-1, 3).mean(0), img.reshape(-1, 3).mean(0), rtol=1e-5)
    # level 1 of an even-sized image is the plain 2 × 2 mean
    even = rng.random((8, 4, 3)).astype(np.float32)
    np.testing.assert_allclose(mip_levels(even)[1], even.reshape(4, 2, 2, 2, 3).mean(axis=(1, 3)), rtol=1e-6)
    assert len(mip_levels(img, mipmapped=False)) == 1


def _screen_quad(width, height, tex_scale=1.0):
    """A window-filling quad in clip space (w = 1): u = tex_scale·(x + 1)/2 across, v the
    same upwards — so ∂u/∂x = tex_scale/width per pixel exactly."""
    positions = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    uvs = tex_scale * np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    triangles = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    fb = Framebuffer.create(width, height)
    vis = draw(fb, positions, triangles, np.eye(4), PipelineState(cull=Cull.NONE))
    return Fragments(vis), positions, uvs, triangles


@pytest.mark.parametrize("level", [0, 1, 2, 3])
def test_trilinear_picks_the_level_of_a_power_of_two_footprint(level):
    """A window of 16² pixels showing a 16·2^L texture once: ρ = 2^L, λ = L exactly, so
    trilinear equals the bilinear lookup in mip level L."""
    n = 16
    rng = np.random.default_rng(4)
    img = rng.random((n << level, n << level, 3)).astype(np.float32)
    frags, positions, uvs, triangles = _screen_quad(n, n)
    tex = _texture(img, "trilinear")
    got, taps = sample_albedo(texture_set([tex]), np.zeros(2, np.int64), frags.pixels, frags.tri, frags.bary,
                              frags.shape, triangles, uvs, positions, np.eye(4))
    assert taps.all()
    lv = mip_levels(img)[level].astype(np.float64)
    b = frags.bary.astype(np.float64)
    tri_uv = uvs[triangles[frags.tri]]
    uv = (1 - b[:, :1] - b[:, 1:]) * tri_uv[:, 0] + b[:, :1] * tri_uv[:, 1] + b[:, 1:] * tri_uv[:, 2]
    want = np.array([_bilinear(lv, u, v) for u, v in uv])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_trilinear_blends_two_levels_by_the_fraction_of_lambda():
    """ρ = 2^1.5: half of level 1 and half of level 2."""
    n = 16
    rng = np.random.default_rng(5)
    img = rng.random((64, 64, 3)).astype(np.float32)
    frags, positions, uvs, triangles = _screen_quad(n, n, tex_scale=2 ** 1.5 * n / 64)
    got, _ = sample_albedo(texture_set([_texture(img, "trilinear")]), np.zeros(2, np.int64), frags.pixels,
                           frags.tri, frags.bary, frags.shape, triangles, uvs, positions, np.eye(4))
    levels = [lv.astype(np.float64) for lv in mip_levels(img)]
    b = frags.bary.astype(np.float64)
    tri_uv = uvs[triangles[frags.tri]]
    uv = (1 - b[:, :1] - b[:, 1:]) * tri_uv[:, 0] + b[:, :1] * tri_uv[:, 1] + b[:, 1:] * tri_uv[:, 2]
    want = np.array([0.5 * _bilinear(levels[1], u, v) + 0.5 * _bilinear(levels[2], u, v) for u, v in uv])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def _floor_scene(filt="trilinear", size=96, origin=(0.3, 1.2, 5.0)):
    cam = Camera(origin, (0.0, 0.0, -3.0), (0, 1, 0), 55.0, 0.1, 100.0, size, size)
    tex = Texture("checker", checker(256, 16), filt, "repeat")
    mats = {"floor": Material("floor", (0.45, 0.45, 0.45), texture=tex)}
    m = shapes.compose_transform((0, 0, 0), (0, 20, 0), 1)
    floor = Object("floor", "plane", {}, m, "floor", shapes.transform_mesh(shapes.plane((12.0, 12.0), 3), m))
    light = DirectionalLight((0.2, -1.0, -0.3), (2.0, 2.0, 2.0))
    return Scene("floor", "test", (), cam, (light,), mats, (floor,))


def test_level_of_detail_derivatives_match_finite_differences():
    """The exact window derivatives of (u, v) (homogeneous barycentrics) agree with
    central differences of the perspective-correct uv at the neighbouring pixel centres."""
    scene = _floor_scene(size=128)
    g = scene_geometry(scene)
    view, proj = camera_matrices(scene.camera)
    fb = Framebuffer.create(128, 128)
    vis = draw(fb, g.positions, g.triangles, proj @ view, PipelineState(cull=Cull.NONE))
    frags = Fragments(vis)
    d = uv_derivatives(frags.pixels, frags.tri, frags.bary, frags.shape, g.triangles, g.uvs, g.positions,
                       proj @ view)
    # uv per pixel from the visibility buffer's barycentrics
    b = frags.bary.astype(np.float64)
    tri_uv = g.uvs[g.triangles[frags.tri]]
    uv = (1 - b[:, :1] - b[:, 1:]) * tri_uv[:, 0] + b[:, :1] * tri_uv[:, 1] + b[:, 1:] * tri_uv[:, 2]
    img = np.full((128, 128, 2), np.nan)
    tri_img = np.full((128, 128), -1)
    img.reshape(-1, 2)[frags.pixels] = uv
    tri_img.reshape(-1)[frags.pixels] = frags.tri
    i, j = np.divmod(frags.pixels, 128)
    inner = (i > 0) & (i < 127) & (j > 0) & (j < 127)
    i, j, dd = i[inner], j[inner], d[inner]
    same = ((tri_img[i, j - 1] == tri_img[i, j]) & (tri_img[i, j + 1] == tri_img[i, j])
            & (tri_img[i - 1, j] == tri_img[i, j]) & (tri_img[i + 1, j] == tri_img[i, j]))
    assert same.sum() > 5000
    i, j, dd = i[same], j[same], dd[same]
    fdx = (img[i, j + 1] - img[i, j - 1]) / 2
    fdy = (img[i + 1, j] - img[i - 1, j]) / 2
    scale = np.abs(np.concatenate([fdx, fdy], axis=1)).max(axis=1, keepdims=True)
    err = np.abs(np.concatenate([fdx, fdy], axis=1) - dd) / scale
    assert np.median(err) < 1e-3 and err.max() < 2e-2  # float32 barycentrics, second-order terms


def test_trilinear_averages_what_bilinear_aliases_in_the_distance():
    """Far down a checker floor (many texels per pixel) trilinear tends to the texture's
    mean, bilinear still shows texels; near the camera (magnified) they agree."""
    tri, bil = (render(_floor_scene(f, 128), "forward", {}, "phong") for f in ("trilinear", "bilinear"))
    lit = tri.object_id == 0
    rows = np.flatnonzero(lit.any(axis=1))
    far, near = rows[:6], rows[-20:]
    def spread(frame, r):
        return float(frame.color[r][lit[r]][:, 1].std())
    assert spread(tri, far) < 0.5 * spread(bil, far)
    np.testing.assert_allclose(tri.color[near], bil.color[near], rtol=1e-5, atol=1e-6)


def test_textured_albedo_replaces_the_material_albedo_in_every_shading_mode():
    """A uniform texture of value a renders as the untextured material of albedo a, per
    fragment, vertex and face (OpenGL's modulate with a separate specular colour)."""
    a = (0.6, 0.3, 0.15)
    base = _floor_scene("trilinear", 64)
    tex = Texture("file", np.full((8, 8, 3), a, np.float32), "trilinear", "repeat")
    for spec in ((0.0, 0.0, 0.0), (0.2, 0.2, 0.2)):
        textured = dataclasses.replace(base, materials={
            "floor": Material("floor", a, spec, 20.0, texture=tex)})
        plain = dataclasses.replace(base, materials={"floor": Material("floor", a, spec, 20.0)})
        for shading in ("phong", "gouraud", "flat"):
            t = render(textured, "forward", {}, shading)
            p = render(plain, "forward", {}, shading)
            np.testing.assert_allclose(t.color, p.color, rtol=2e-6, atol=1e-7)
            assert t.work["texture_taps"] == p.work["texture_taps"] + int((t.object_id == 0).sum())


def _mirror_scene(size=48):
    """The checker floor (bilinear: far away, trilinear would show its mean, the untextured
    albedo), a textured box and a mirror wall behind them, under a point light."""
    base = _floor_scene("bilinear", size)
    mats = dict(base.materials, mirror=Material("mirror", (0.0, 0.0, 0.0), mirror=(0.9, 0.9, 0.9)),
                box=Material("box", (0.5, 0.5, 0.5), texture=Texture("checker", checker(32, 2), "trilinear")))
    m_box = shapes.compose_transform((0.0, 0.6, -1.0), (0, 30, 0), 1)
    m_wall = shapes.compose_transform((0.0, 1.5, -4.0), (90, 0, 0), 1)
    box = Object("box", "box", {}, m_box, "box", shapes.transform_mesh(shapes.box((1.0, 1.0, 1.0)), m_box))
    wall = Object("wall", "plane", {}, m_wall, "mirror", shapes.transform_mesh(shapes.plane((6.0, 3.0)), m_wall))
    light = PointLight((1.5, 4.0, 1.0), (30.0, 30.0, 30.0))
    return dataclasses.replace(base, materials=mats, objects=base.objects + (box, wall), lights=(light,))


def test_textures_reach_mirrors_and_every_technique():
    """The checker shows in the mirror's reflected world (the reflected draw samples with
    its own matrix: take the reflected floor's texels away and the mirror changes), and
    every technique renders the textured scene."""
    from rasterizer.techniques import registry

    scene = _mirror_scene()
    plain = dataclasses.replace(scene, materials=dict(scene.materials, floor=Material("floor", (0.45,) * 3)))
    t, p = render(scene, "mirror", {}, "phong"), render(plain, "mirror", {}, "phong")
    in_mirror = t.object_id == 2
    assert in_mirror.sum() > 50
    assert np.abs(t.color[in_mirror] - p.color[in_mirror]).max() > 0.05
    for name in registry():
        frame = render(scene, name, {}, "phong")
        assert np.isfinite(frame.color).all()
        assert frame.color[frame.object_id == 0].std() > 0.02, name


def test_texture_upload_is_its_own_pass_skipped_without_textures_and_reused_with_a_memo():
    from rasterizer import PassMemo

    scene = _floor_scene("trilinear", 32)
    plain = dataclasses.replace(scene, materials={"floor": Material("floor", (0.45,) * 3)})
    def entry(frame):
        return [p for p in frame.passes if p["name"] == "textures"]
    assert entry(render(plain, "forward")) == [
        {"name": "textures", "status": "skipped", "reason": "scene has no albedo texture"}]
    ran = render(scene, "forward")
    assert [p["status"] for p in entry(ran)] == ["ran"] and "textures" in ran.time_s
    memo = PassMemo(scene)
    first = render(scene, "forward", {}, "phong", memo)
    again = render(scene, "shadow_volume", {}, "phong", memo)
    assert [p["status"] for p in entry(again)] == ["reused"]
    lit = first.object_id == 0
    np.testing.assert_array_equal(first.color[lit], ran.color[lit])


# --- environment lookups -----------------------------------------------------------


def _directions(rng, n):
    """n directions of every length, with the mapping's special cases first: the poles,
    the zero vector, the u seam from both sides, texel centres and rows exactly."""
    d = rng.normal(size=(n, 3)) * rng.choice([1e-200, 1e-3, 1.0, 1e3], size=(n, 1))
    special = [[0, 1, 0], [0, -1, 0], [0, 0, 0], [0, 0, -1], [1e-17, 0.3, -1], [-1e-17, 0.3, -1],
               [0, 0, 1], [1, 0, 0], [-1, 0, 0]]
    centres = envmaps.texel_directions(8, 16).reshape(-1, 3)
    return np.concatenate([special, centres, d])


@pytest.mark.parametrize("shape", [(2, 3), (8, 16), (64, 128)])
def test_equirect_lookup_is_the_scene_models_bilinear_envmap(shape):
    rng = np.random.default_rng(7)
    image = rng.random(shape + (3,)).astype(np.float32) * 10
    d = _directions(rng, 5000)
    expected = envmaps.lookup(image, d)
    # the same operations; numpy's and libm's arctan2/arccos may differ by an ulp
    np.testing.assert_allclose(sample_equirect(image, d), expected, rtol=1e-6, atol=1e-6)
    block = sample_equirect(image, d[9:9 + 128].reshape(8, 16, 3))  # any leading shape, float32 input too
    np.testing.assert_allclose(block.reshape(-1, 3), expected[9:9 + 128], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(sample_equirect(image, d.astype(np.float32)),
                               envmaps.lookup(image, d.astype(np.float32)), rtol=1e-6, atol=1e-6)


def test_equirect_lookup_hits_texel_centres_and_wraps_in_u():
    image = np.random.default_rng(3).random((8, 16, 3)).astype(np.float32)
    centres = envmaps.texel_directions(8, 16)[1:-1]  # rows 0 and 7 are the poles: one direction each
    np.testing.assert_allclose(sample_equirect(image, centres), image[1:-1], rtol=1e-6, atol=1e-7)
    # halfway between the last column's centre and the first's, across the seam at u = 0
    u, v = np.array([0.0, 1.0 - 1e-12]), np.array([3 / 7, 3 / 7])
    seam = sample_equirect(image, envmaps.uv_to_direction(u, v))
    np.testing.assert_allclose(seam, [(image[3, 0] + image[3, 15]) / 2] * 2, rtol=1e-5)


def test_equirect_lookup_of_non_finite_directions_is_the_scene_models():
    image = np.random.default_rng(5).random((4, 8, 3)).astype(np.float32)
    bad = np.array([[np.nan, 0.0, 1.0], [0.0, 1.0, 0.0], [np.inf, 0.0, 1.0], [0.3, -0.2, 0.5]])
    with np.errstate(invalid="ignore"):
        expected = envmaps.lookup(image, bad)
        got = sample_equirect(image, bad)
    assert np.isnan(got[[0, 2]]).all() and np.isfinite(got[[1, 3]]).all()
    np.testing.assert_array_equal(got, expected)
