"""Albedo textures in both renderers: the same texel lands on the same pixel, and a
bilinear texture under a point light is the reference at the pixel centres (marker
`mitsuba`)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from harness import metrics
from harness.cache import ReferenceCache
from harness.reference import ReferenceSettings, reference
from rasterizer import render
from scenes import shapes
from scenes.model import Camera, Material, Object, PointLight, Scene, Texture

pytestmark = pytest.mark.mitsuba

FLOAT32_RENDER_RELMSE = (30 * 2.0**-24) ** 2  # as tests/harness/test_ground_truth.py


@pytest.fixture(scope="module")
def mi():
    from harness.variant import activate, choose_variant

    return activate(choose_variant())


def textured_plane(image, filt, size=64):
    """A 2 × 2 m textured plane standing in the xy-plane (rotated about x and tilted about
    y), seen from the front at an angle, under a point light: a flip of u or v, or a
    transposed texture, moves every texel."""
    cam = Camera((0.5, 0.3, 2.6), (0.0, 0.0, 0.0), (0, 1, 0), 45.0, 0.1, 20.0, size, size)
    tex = Texture("file", np.ascontiguousarray(image, np.float32), filt, "repeat")
    mats = {"board": Material("board", tuple(float(c) for c in image.reshape(-1, 3).mean(0)), texture=tex)}
    m = shapes.compose_transform((0, 0, 0), (90, 25, 0), 1)
    board = Object("board", "plane", {}, m, "board", shapes.transform_mesh(shapes.plane((2.0, 2.0)), m))
    light = PointLight((1.0, 1.5, 3.0), (20.0, 20.0, 20.0))
    return Scene("board", "test", (), cam, (light,), mats, (board,))


@pytest.mark.parametrize("filt", ["nearest", "bilinear", "trilinear"])
def test_a_single_bright_texel_lands_on_the_same_pixel(mi, tmp_path, filt):
    """One bright texel (row 5, column 12 of a 16 × 16 black texture: off every axis of
    symmetry) is brightest at the same pixel (±1) in the rasterizer and the reference."""
    image = np.full((16, 16, 3), 0.02, np.float32)
    image[5, 12] = 1.0
    scene = textured_plane(image, filt)
    frame = render(scene)
    ref = reference(mi, scene, ReferenceSettings(spp=16, seeds=2), ReferenceCache(tmp_path / "cache"))
    ours = np.unravel_index(np.argmax(frame.color[..., 1]), frame.color.shape[:2])
    theirs = np.unravel_index(np.argmax(ref.mean[..., 1]), ref.mean.shape[:2])
    assert max(abs(int(a) - int(b)) for a, b in zip(ours, theirs)) <= 1, (ours, theirs)
    # and it is the texel's own spot: the wrong texel (v not flipped: row 10) lies elsewhere
    flipped = image[::-1].copy()
    wrong = render(dataclasses.replace(scene, materials={"board": dataclasses.replace(
        scene.materials["board"], texture=Texture("file", flipped, filt, "repeat"))}))
    moved = np.unravel_index(np.argmax(wrong.color[..., 1]), wrong.color.shape[:2])
    assert max(abs(int(a) - int(b)) for a, b in zip(moved, theirs)) > 3


def test_bilinear_texture_is_the_reference_at_the_pixel_centres(mi, tmp_path):
    """Under a point light the reference at a pixel centre is deterministic: a bilinear
    texture agrees with it to float32 precision (both sample the same texels with the
    same filter at the same point), and trilinear differs by its blur alone."""
    rng = np.random.default_rng(7)
    image = rng.uniform(0.05, 0.95, (32, 24, 3)).astype(np.float32)
    scene = textured_plane(image, "bilinear")
    ref = reference(mi, scene, ReferenceSettings(spp=16, seeds=2), ReferenceCache(tmp_path / "cache"))
    if ref.meta.get("pixel_sampling") != "centre":
        pytest.skip("the scalar fallback's reference averages each pixel's area")
    frame = render(scene)
    inner = metrics.valid_mask(frame.object_id, frame.object_id, edge_px=1) & (frame.object_id == 0)
    assert inner.sum() > 1500
    error = metrics.relmse(frame.color, ref.mean, inner).value
    floor = metrics.noise_floor(ref.mean, ref.variance, inner)
    assert error <= 2 * floor + FLOAT32_RENDER_RELMSE, (error, floor)
    # the texture is what is compared: the plain mean albedo is far off
    plain = render(dataclasses.replace(scene, materials={"board": Material("board", scene.materials["board"].albedo)}))
    assert metrics.relmse(plain.color, ref.mean, inner).value > 1000 * (error + FLOAT32_RENDER_RELMSE)
