"""Work counters (rasterizer.frame.Work, docs/work.md) on cases counted by hand."""
from __future__ import annotations

import numpy as np
import pytest

from rasterizer import render
from rasterizer.frame import WORK_COUNTERS, PassMemo, Work
from rasterizer.framebuffer import Framebuffer
from rasterizer.pipeline import draw
from rasterizer.state import Cull, DepthState, Func, PipelineState, StencilFace, StencilOp, StencilState
from rasterizer.techniques import shadow_map
from scenes import load

N = 64


def _quad(z=0.0, x0=-1.0, y0=-1.0, x1=1.0, y1=1.0):
    """Two CCW triangles of an axis-aligned rectangle at NDC depth z (identity matrices)."""
    pos = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    return pos, np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def _draw(fb, pos, tris, state):
    work = Work()
    vis = draw(fb, pos, tris, np.eye(4), state, work=work)
    return work, vis


def test_full_screen_quad_rasterizes_each_pixel_once():
    fb = Framebuffer.create(N, N)
    work, vis = _draw(fb, *_quad(), PipelineState(cull=Cull.NONE))
    assert (work.triangles, work.draws) == (2, 1)
    # the shared diagonal is covered once (top-left rule): N² fragments, N² depth tests
    assert work.fragments_rasterized == work.depth_tests == work.fragments_passed == N * N
    assert work.stencil_ops == 0 and vis.fragments == N * N


def test_second_quad_behind_is_tested_but_never_passes():
    fb = Framebuffer.create(N, N)
    _draw(fb, *_quad(z=0.0), PipelineState(cull=Cull.NONE))
    work, _ = _draw(fb, *_quad(z=0.5), PipelineState(cull=Cull.NONE))
    assert work.fragments_rasterized == work.depth_tests == N * N
    assert work.fragments_passed == 0


def test_culled_and_depth_off_draws():
    fb = Framebuffer.create(N, N)
    pos, tris = _quad()
    work, _ = _draw(fb, pos, tris[:, ::-1], PipelineState(cull=Cull.BACK))  # clockwise: both culled
    assert work.triangles == 2 and work.fragments_rasterized == 0 and work.depth_tests == 0
    work, _ = _draw(fb, pos, tris, PipelineState(depth=DepthState(test=False, write=False), cull=Cull.NONE))
    assert work.fragments_rasterized == work.fragments_passed == N * N and work.depth_tests == 0


def test_stencil_volume_counts_its_square():
    """A pixel-aligned square of 16 × 16 pixels: every covered pixel makes one stencil
    test; those that fail it make no depth test (GL 4.6 §17.3: stencil before depth)."""
    fb = Framebuffer.create(N, N)
    fb.clear(stencil=0)
    # pixels 8..23 in x and y: NDC edges at pixel boundaries 8/64 and 24/64 of the width
    lo, hi = 8 / N * 2 - 1, 24 / N * 2 - 1
    square = _quad(0.0, lo, -hi, hi, -lo)
    count = PipelineState(depth=DepthState(True, Func.LESS, False), cull=Cull.NONE,
                          color_mask=(False,) * 4, stencil=StencilState.both(StencilFace(dppass=StencilOp.INCR)))
    work, _ = _draw(fb, *square, count)
    assert work.fragments_rasterized == work.stencil_ops == work.depth_tests == work.fragments_passed == 256
    assert int((fb.stencil == 1).sum()) == 256
    never = PipelineState(depth=DepthState(True, Func.LESS, False), cull=Cull.NONE, color_mask=(False,) * 4,
                          stencil=StencilState.both(StencilFace(Func.EQUAL, 7)))
    work, _ = _draw(fb, *square, never)
    assert work.stencil_ops == 256 and work.depth_tests == 0 and work.fragments_passed == 0


def test_forward_frame_counts():
    scene = load("box_on_plane", width=N, height=N)
    f = render(scene, "forward")
    w = f.work
    assert set(WORK_COUNTERS) | {"passes"} == set(w)
    covered = int((f.object_id >= 0).sum())
    assert w["draws"] == 1
    assert w["triangles"] == sum(len(o.mesh.triangles) for o in scene.objects)
    assert w["fragments_shaded"] == covered  # one shading evaluation per visible pixel
    assert w["fragments_passed"] >= covered  # overdraw passes the test, then is overwritten
    assert w["texture_taps"] == 0  # no environment, no shadow map
    assert w["passes"] == sum(1 for p in f.passes if p["status"] != "skipped")


def test_shadow_map_taps_are_pcf_squared_per_fragment_and_light():
    scene = load("grazing_light", width=N, height=N)
    frames = {pcf: render(scene, "shadow_map", {"pcf": pcf}) for pcf in (1, 3)}
    k = int((frames[1].object_id >= 0).sum())
    lights = len(scene.lights)
    assert frames[1].work["texture_taps"] == k * lights
    assert frames[3].work["texture_taps"] == 9 * k * lights
    res = shadow_map.TECHNIQUE.resolve({})["resolution"]
    # the light's depth pass rasterizes into a res² map: far more fragments than the camera's
    assert frames[1].work["draws"] == 1 + lights
    assert frames[1].work["fragments_rasterized"] > res * res / 4


def test_multi_light_shades_each_fragment_once_per_sample():
    scene = load("area_light", width=N, height=N)
    f = render(scene, "multi_light", {"samples": 4})
    k = int((f.object_id >= 0).sum())
    assert f.work["fragments_shaded"] == k + 4 * k  # the camera pass + one pass per sample


@pytest.mark.parametrize("biases", [(0.0, 1e-3, 2e-3)])
def test_sweep_records_count_their_standalone_work(biases):
    """A sweep shares its camera pass and depth map, but each set's record counts the
    work a render of its own does (as its time counts the reused passes)."""
    scene = load("grazing_light", width=N, height=N)
    grid = [{"bias": b, "pcf": 3} for b in biases]
    sw = shadow_map.sweep(scene, grid)
    alone = [render(scene, "shadow_map", p).work for p in grid]
    for i in range(len(grid)):
        assert sw.frame(i).work == alone[i]
    memo = PassMemo(scene)
    render(scene, "shadow_map", grid[0], memo=memo)
    again = render(scene, "shadow_map", grid[1], memo=memo)
    assert again.work == alone[1]
