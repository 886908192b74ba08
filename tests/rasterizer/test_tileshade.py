"""The fused per-tile shading path (rasterizer.tileshade) against the separate passes."""
from __future__ import annotations

import dataclasses

import numba
import numpy as np
import pytest

from rasterizer import render
from rasterizer.frame import PassLog, Work
from rasterizer.framebuffer import Framebuffer
from rasterizer.passes import prepare
from rasterizer.state import Blend, Cull, PipelineState
from rasterizer.tileshade import Shader, draw_shaded
from scenes import load

SIZE = 96


def _fused(scene):
    v = prepare(scene, PassLog())
    g = v.geo
    shader = Shader.create(g.triangles, g.positions, g.normals, g.face_normals, g.tri_object, g.albedo,
                           g.specular, g.exponent, g.emission, scene.ambient, v.eye, v.emitters)
    fb = Framebuffer.create(scene.camera.width, scene.camera.height)
    work = Work()
    vis = draw_shaded(fb, shader, v.view_proj, PipelineState(cull=Cull.NONE), work=work)
    return fb, vis, work


@pytest.mark.parametrize("name", ["box_on_plane", "stairs", "area_light", "torus_self_shadow"])
@pytest.mark.parametrize("ambient", [None, (0.05, 0.1, 0.2)])
def test_fused_colour_is_forwards_colour_bit_for_bit(name, ambient):
    """Point, spot and area-light samples, specular and emissive materials, with and
    without ambient light: the fused kernel computes what forward's
    interpolate/shade/lighting passes compute."""
    scene = load(name, width=SIZE, height=SIZE)
    if ambient is not None:
        scene = dataclasses.replace(scene, ambient=ambient)
    fb, vis, work = _fused(scene)
    frame = render(scene, "forward")
    covered = vis.tri >= 0
    assert np.array_equal(covered, frame.object_id >= 0)
    assert np.array_equal(fb.color[..., :3][covered], frame.color[covered])
    assert np.all(fb.color[..., 3][covered] == 1.0)
    assert np.all(fb.color[~covered] == 0.0)  # untouched: the clear colour
    assert work.fragments_shaded == int(covered.sum()) == frame.work["fragments_shaded"]
    assert work.fragments_rasterized == frame.work["fragments_rasterized"]


def test_fused_image_does_not_depend_on_thread_count():
    scene = load("torus_self_shadow", width=200, height=136)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = _fused(scene)[0].color.copy()
        numba.set_num_threads(before)
        many = _fused(scene)[0].color
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(one, many)


def test_fused_draw_refuses_states_it_does_not_implement():
    scene = load("box_on_plane", width=32, height=32)
    v = prepare(scene, PassLog())
    g = v.geo
    shader = Shader.create(g.triangles, g.positions, g.normals, g.face_normals, g.tri_object, g.albedo,
                           g.specular, g.exponent, g.emission, scene.ambient, v.eye, v.emitters)
    with pytest.raises(ValueError, match="blending off"):
        draw_shaded(Framebuffer.create(32, 32), shader, v.view_proj, PipelineState(blend=Blend.ADD))
