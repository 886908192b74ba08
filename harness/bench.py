"""`penumbra bench raster`: rasterizer throughput on fixed meshes.

Cases (at res × res): `quad` (2 triangles covering the screen), `sphere20k` (an
icosphere of 20 480 triangles filling ~80 % of the image height), `grid200k` (a
screen-covering 317×317-quad grid, 200 978 triangles). Modes: `depth` (depth test and
write only) and `shaded` (visibility buffer, normal interpolation, Lambert lighting
from one directional light, colour written). A frame includes clearing the buffers.
Each case is run once to warm up, then `repeats` times; the median is reported. The
framebuffer and visibility buffer are reused from frame to frame, as a renderer does.
"""
from __future__ import annotations

import statistics
import time

import numba
import numpy as np

from rasterizer import transforms
from rasterizer.framebuffer import Framebuffer
from rasterizer.interpolate import Fragments
from rasterizer.pipeline import VisBuffer, blend, draw
from rasterizer.shading import build_emitters, direct_radiance
from rasterizer.state import DEPTH_ONLY, Cull, PipelineState
from scenes import shapes
from scenes.model import DirectionalLight

CASES = ("quad", "sphere20k", "grid200k")
MODES = ("depth", "shaded")


def _grid(n: int):
    """n×n quads over [−1, 1]² at z = 0, as (positions (N, 3), normals, triangles)."""
    xs = np.linspace(-1.0, 1.0, n + 1)
    x, y = np.meshgrid(xs, xs)
    pos = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
    return pos, np.tile([0.0, 0.0, 1.0], (len(pos), 1)), tris


def case_geometry(case: str):
    """(positions, normals, triangles, view_proj) of a benchmark case."""
    view = transforms.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0))
    proj = transforms.perspective(45.0, 1.0, 0.1, 10.0)
    if case == "quad":
        pos, nrm, tris = _grid(1)
        return pos * 1.0, nrm, tris, np.eye(4)
    if case == "grid200k":
        pos, nrm, tris = _grid(317)
        return pos, nrm, tris, np.eye(4)
    if case == "sphere20k":
        m = shapes.icosphere(1.0, 5)
        # writable copies of the mesh's read-only arrays, as a render's world-space
        # geometry is: numba compiles the kernels once per array type, read-only included
        return np.array(m.positions), np.array(m.normals), np.array(m.triangles), proj @ view
    raise ValueError(f"unknown bench case '{case}' (known: {', '.join(CASES)})")


def _frame(fb, vis, pos, nrm, tris, view_proj, mode, emitters):
    """One frame into fb (reusing the visibility buffer `vis`, as a renderer reuses its
    render targets); returns the number of fragments that passed the depth test."""
    if mode == "depth":
        fb.clear(depth=1.0)
        return draw(fb, pos, tris, view_proj, DEPTH_ONLY).fragments
    fb.clear(color=(0, 0, 0, 1), depth=1.0)
    state = PipelineState(cull=Cull.NONE)
    vis = draw(fb, pos, tris, view_proj, state, reuse=vis)
    frags = Fragments(vis)
    n = frags.interpolate(tris, nrm, np.float32, unit=True)
    p = frags.interpolate(tris, pos, np.float64)
    mat = np.zeros(len(frags), np.int32)  # one Lambertian material, albedo 0.8
    rad = direct_radiance(p, n, (0.0, 0.0, 3.0), mat, np.full((1, 3), 0.8), np.zeros((1, 3)), np.ones(1), emitters)[:, 0]
    blend(fb, vis, rad, state, frags.pixels)
    return vis.fragments


def bench_raster(res: int = 1024, repeats: int = 10, cases=CASES, modes=MODES, progress=None) -> list[dict]:
    """Median ms per frame and fragments/s for each (case, mode)."""
    emitters = build_emitters([DirectionalLight((0.3, -0.5, -1.0), (3.0, 3.0, 3.0))])
    rows = []
    for case in cases:
        pos, nrm, tris, view_proj = case_geometry(case)
        for mode in modes:
            fb = Framebuffer.create(res, res)
            vis = VisBuffer.empty(res, res)
            fragments = _frame(fb, vis, pos, nrm, tris, view_proj, mode, emitters)  # warm-up (and JIT)
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                _frame(fb, vis, pos, nrm, tris, view_proj, mode, emitters)
                times.append(time.perf_counter() - start)
            median = statistics.median(times)
            rows.append({
                "case": case, "mode": mode, "res": res, "triangles": int(len(tris)),
                "ms_median": median * 1e3, "ms_min": min(times) * 1e3,
                "fragments": int(fragments), "fragments_per_s": fragments / median,
                "threads": numba.get_num_threads(), "repeats": repeats,
            })
            if progress:
                progress(rows[-1])
    return rows


def bench_ground_truth(mi, res: int = 512, spp: int = 64, area_samples: int = 256, repeats: int = 3,
                       progress=None) -> list[dict]:
    """Seconds for a path-traced reference (`box_on_plane`, spp, one seed per repeat),
    the hard-visibility oracle (primary hit + one shadow ray per pixel, `box_on_plane`)
    and the area-light oracle (`area_light`, area_samples stratified rays per pixel),
    all at res², with the active Mitsuba variant. Each is run once to warm the JIT,
    then `repeats` times; medians are reported."""
    import tempfile

    from scenes import load

    from . import oracle
    from .mitsuba_scene import integrator_depth, to_mitsuba
    from .reference import estimate

    rows = []
    with tempfile.TemporaryDirectory() as work:
        hard_scene = load("box_on_plane", width=res, height=res)
        area_scene = load("area_light", width=res, height=res)
        hard_mi = to_mitsuba(mi, hard_scene, work, spp=spp)
        area_mi = to_mitsuba(mi, area_scene, work)

        def reference():  # one estimate, as references are made (pixel centres, harness.transport)
            estimate(mi, hard_mi, hard_scene, spp, 0, integrator_depth(hard_scene))

        def hard():
            hit = oracle.primary(mi, hard_mi, hard_scene)
            oracle.hard_visibility(mi, hard_mi, hard_scene, hit)

        def area():
            hit = oracle.primary(mi, area_mi, area_scene)
            oracle.area_visibility(mi, area_mi, area_scene, hit, 0, area_samples)

        for case, fn, samples in (("reference", reference, spp), ("hard_oracle", hard, 1),
                                  ("area_oracle", area, area_samples)):
            fn()
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                fn()
                times.append(time.perf_counter() - start)
            median = statistics.median(times)
            rows.append({"case": case, "variant": mi.variant(), "res": res, "samples_per_pixel": samples,
                         "s_median": median, "samples_per_s": samples * res * res / median, "repeats": repeats})
            if progress:
                progress(rows[-1])
    return rows


#: The library scene each technique is benchmarked on (one it applies to).
TECHNIQUE_SCENES = {
    "forward": "box_on_plane", "planar": "box_on_plane", "shadow_texture": "stairs",
    "shadow_volume": "torus_self_shadow", "shadow_map": "grazing_light",
    "multi_light": "area_light", "plateaus": "area_light", "pcss": "area_light",
    "planar_layers": "area_light", "soft_shadow_volume": "area_light", "csm": "grazing_light",
    "vsm": "stacked_occluders", "esm": "stacked_occluders", "msm": "stacked_occluders",
}


def bench_techniques(res: int = 512, repeats: int = 5, progress=None) -> list[dict]:
    """Median ms of a res² render per registered technique (default parameters, or a
    bias that removes acne for shadow_map), each alternating with `forward` on the same
    scene (`forward_ms`: the baseline its ratio is taken against, measured in the same
    run), plus a 32-value shadow-map bias sweep that reuses the light's depth against
    one render of the same settings."""
    from rasterizer import registry, render
    from rasterizer.techniques import shadow_map
    from scenes import load

    def medians_ms(*fns):
        """Median ms of each fn, their runs interleaved (after one warm-up each)."""
        for fn in fns:
            fn()  # warm-up (JIT)
        times = [[] for _ in fns]
        for _ in range(repeats):
            for fn, ts in zip(fns, times):
                start = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - start)
        return [statistics.median(ts) * 1e3 for ts in times]

    rows = []
    for name in registry():
        scene_name = TECHNIQUE_SCENES.get(name, "box_on_plane")
        scene = load(scene_name, width=res, height=res)
        params = {"slope_bias": 1.0} if name == "shadow_map" else {}
        ms, forward_ms = medians_ms(lambda: render(scene, name, params), lambda: render(scene, "forward"))
        rows.append({"case": name, "scene": scene_name, "res": res, "params": params, "ms_median": ms,
                     "forward_ms": forward_ms, "repeats": repeats})
        if progress:
            progress(rows[-1])
    scene = load("grazing_light", width=res, height=res)
    base = {"slope_bias": 1.0, "pcf": 3}
    grid = [{**base, "bias": float(b)} for b in np.linspace(0.0, 2e-3, 32)]
    one, many = medians_ms(lambda: render(scene, "shadow_map", base), lambda: shadow_map.sweep(scene, grid))
    rows.append({"case": "shadow_map bias sweep ×32", "scene": "grazing_light", "res": res, "params": base,
                 "ms_median": many, "single_render_ms": one, "ratio": many / one, "repeats": repeats})
    if progress:
        progress(rows[-1])
    return rows
