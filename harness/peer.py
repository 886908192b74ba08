"""Mesa's llvmpipe as a peer for `penumbra bench raster --peer` and `bench techniques --peer`.

The only home of the OpenGL code: the same meshes penumbra's benchmarks draw, drawn with
real OpenGL 3.3 core through `moderngl` on an EGL standalone context (no window, no
display), which on Debian is Mesa's llvmpipe — a CPU rasterizer with an LLVM JIT, the
bar penumbra's numba kernels are measured against. `LIBGL_ALWAYS_SOFTWARE=1` is set
(unless already set) before the first context, so a machine with a GPU still gets
llvmpipe; a context whose renderer is not llvmpipe counts as no peer.

Raster cases (RasterPeer): harness.bench.case_geometry's meshes at res × res, in the
pipeline state penumbra's bench uses — `depth`: a depth-only framebuffer (no colour
attachment), depth test and write, back faces culled as penumbra's DEPTH_ONLY state
culls them, only depth cleared (as penumbra's depth frame clears only depth);
`shaded`: no culling (penumbra's Cull.NONE), interpolated normals, Lambert from
bench_raster's directional light with albedo 0.8, written into an RGBA32F colour
target; colour and depth cleared. A frame is clear, draw, `ctx.finish()`; nothing is
read back (penumbra's frame leaves its image in its framebuffer too); `depth()` and
`color()` read the buffers for tests.

Technique case (ForwardPeer): penumbra's `forward` technique — the scene flattened by
rasterizer.geometry.scene_geometry, its camera's matrices, one draw without culling,
per-fragment ambient + emission (front faces) + Σ over the scene's emitters
(rasterizer.shading.build_emitters: point, spot with Mitsuba's linear falloff,
directional, rect-light patches; sphere lights as points) of the one-sided Lambert +
normalized Blinn-Phong BRDF, exactly rasterizer.shading's model. A frame is clear,
draw, finish and the read-back of the RGBA32F colour into a numpy array (penumbra's
forward frame ends with its image in memory too).

Both keep their GL context and buffers for their lifetime: make one per case and call
`frame()` once per repeat. GL's window row 0 is the bottom; everything this module
returns is flipped to penumbra's row 0 at the top (the pixel centres are the same).

`compare_raster` and `compare_forward` time penumbra and the peer in the same run,
alternating frames so both see the same machine state. Before each peer frame the main
thread busy-waits SETTLE_S: numba's OpenMP workers spin-wait for milliseconds after a
parallel region, and without the pause they would spin on llvmpipe's cores through its
frame (a sleep instead would let the cores idle, which costs llvmpipe its wake-ups).
Nothing spins after a peer frame, so penumbra's turn follows at once.
"""
from __future__ import annotations

import functools
import os
import statistics
import time

import numpy as np

#: How to get the peer, for the messages of available().
INSTALL_HINT = ("pip install 'penumbra[peer]' (moderngl) and Debian's libegl1 libegl-mesa0 "
                "libgl1-mesa-dri (`make setup` installs them as root)")

#: The light and material of penumbra's shaded raster frames (harness.bench.bench_raster):
#: a directional light travelling along RASTER_LIGHT_DIRECTION with irradiance
#: RASTER_IRRADIANCE, albedo RASTER_ALBEDO, seen from RASTER_EYE.
RASTER_LIGHT_DIRECTION = (0.3, -0.5, -1.0)
RASTER_IRRADIANCE = (3.0, 3.0, 3.0)
RASTER_ALBEDO = 0.8
RASTER_EYE = (0.0, 0.0, 3.0)

#: Seconds the main thread busy-waits before each timed peer frame (module doc): longer
#: than libgomp's default spin-wait (GOMP_SPINCOUNT 300 000 pauses, ~10–15 ms here).
SETTLE_S = 0.02


def _context():
    """A new standalone EGL OpenGL context (moderngl), llvmpipe preferred."""
    import moderngl

    os.environ.setdefault("LIBGL_ALWAYS_SOFTWARE", "1")
    return moderngl.create_context(standalone=True, backend="egl", require=330)


@functools.lru_cache(maxsize=1)
def _probe() -> tuple[bool, str]:
    try:
        import moderngl  # noqa: F401
    except ImportError as exc:
        return False, f"the llvmpipe peer needs moderngl ({exc}): {INSTALL_HINT}"
    try:
        ctx = _context()
    except Exception as exc:  # noqa: BLE001 - moderngl raises plain Exceptions for EGL failures
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        return False, f"the llvmpipe peer found no EGL OpenGL context ({first}): {INSTALL_HINT}"
    try:
        renderer = f"{ctx.info['GL_RENDERER']} {ctx.info['GL_VERSION']}"
    finally:
        ctx.release()
    if "llvmpipe" not in renderer:
        return False, f"the EGL OpenGL context is '{renderer}', not Mesa's llvmpipe: {INSTALL_HINT}"
    return True, renderer


def available() -> tuple[bool, str]:
    """(True, the GL renderer and version) when moderngl imports and an EGL context on
    llvmpipe can be made; else (False, why and how to get it). Probed once per process."""
    return _probe()


def _f4(a) -> bytes:
    return np.ascontiguousarray(a, np.float32).tobytes()


def _mat(m) -> bytes:
    """A 4×4 matrix (numpy rows, p' = M @ p) as GLSL's column-major mat4."""
    return _f4(np.asarray(m, np.float64).T)


_POSITION_VS = """
#version 330
uniform mat4 view_proj;
in vec3 in_pos;
void main() { gl_Position = view_proj * vec4(in_pos, 1.0); }
"""

_EMPTY_FS = """
#version 330
void main() {}
"""

_SHADED_VS = """
#version 330
uniform mat4 view_proj;
in vec3 in_pos;
in vec3 in_nrm;
out vec3 v_pos;
out vec3 v_nrm;
void main() {
    v_pos = in_pos;
    v_nrm = in_nrm;
    gl_Position = view_proj * vec4(in_pos, 1.0);
}
"""

_LAMBERT_FS = """
#version 330
uniform vec3 eye;
uniform vec3 to_light;    // unit, towards the light
uniform vec3 irradiance;
uniform float albedo;
in vec3 v_pos;
in vec3 v_nrm;
out vec4 frag;
void main() {
    vec3 n = normalize(v_nrm);
    vec3 c = vec3(0.0);
    if (dot(n, eye - v_pos) > 0.0)  // one-sided, as penumbra's shading
        c = albedo / 3.14159265358979 * irradiance * max(dot(n, to_light), 0.0);
    frag = vec4(c, 1.0);
}
"""


class _Context:
    """A peer's GL context, released by close() or at the end of a `with` block."""

    ctx = None

    def close(self) -> None:
        if self.ctx is not None:
            self.ctx.release()
            self.ctx = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RasterPeer(_Context):
    """One bench raster case (harness.bench.case_geometry) and mode ("depth" or
    "shaded") at res × res in its own GL context (module doc). Use as a context manager
    or call close()."""

    def __init__(self, case: str, mode: str, res: int):
        from .bench import MODES, case_geometry

        if mode not in MODES:
            raise ValueError(f"unknown bench mode '{mode}' (known: {', '.join(MODES)})")
        pos, nrm, tris, view_proj = case_geometry(case)
        self.case, self.mode, self.res, self.triangles = case, mode, res, int(len(tris))
        self.ctx = ctx = _context()
        try:
            self._ibo = ctx.buffer(np.ascontiguousarray(tris, np.int32).tobytes())
            self._vbo = ctx.buffer(_f4(pos))
            self._depth = ctx.depth_renderbuffer((res, res))
            if mode == "depth":
                self._prog = ctx.program(vertex_shader=_POSITION_VS, fragment_shader=_EMPTY_FS)
                self._fbo = ctx.framebuffer(depth_attachment=self._depth)
                attrs = [(self._vbo, "3f", "in_pos")]
            else:
                self._prog = ctx.program(vertex_shader=_SHADED_VS, fragment_shader=_LAMBERT_FS)
                self._color = ctx.renderbuffer((res, res), components=4, dtype="f4")
                self._fbo = ctx.framebuffer(color_attachments=[self._color], depth_attachment=self._depth)
                self._nbo = ctx.buffer(_f4(nrm))
                attrs = [(self._vbo, "3f", "in_pos"), (self._nbo, "3f", "in_nrm")]
                to_light = -np.asarray(RASTER_LIGHT_DIRECTION, np.float64)
                self._prog["to_light"].write(_f4(to_light / np.linalg.norm(to_light)))
                self._prog["irradiance"].write(_f4(RASTER_IRRADIANCE))
                self._prog["albedo"].value = RASTER_ALBEDO
                self._prog["eye"].write(_f4(RASTER_EYE))
            self._prog["view_proj"].write(_mat(view_proj))
            self._vao = ctx.vertex_array(self._prog, attrs, self._ibo, index_element_size=4)
        except BaseException:
            ctx.release()
            raise

    def frame(self) -> None:
        """Clear, draw, finish (no read-back)."""
        import moderngl

        ctx = self.ctx
        self._fbo.use()
        ctx.viewport = (0, 0, self.res, self.res)
        if self.mode == "depth":
            ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)  # penumbra's DEPTH_ONLY culls back faces
            ctx.cull_face, ctx.front_face = "back", "ccw"
            self._fbo.clear(depth=1.0)
        else:
            ctx.disable(moderngl.CULL_FACE)  # penumbra's shaded frame: Cull.NONE
            ctx.enable(moderngl.DEPTH_TEST)
            self._fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        ctx.depth_func = "<"
        self._vao.render(moderngl.TRIANGLES)
        ctx.finish()

    def depth(self) -> np.ndarray:
        """(res, res) float32 window depth of the last frame, row 0 at the top."""
        raw = self._fbo.read(attachment=-1, components=1, dtype="f4")
        return np.frombuffer(raw, np.float32).reshape(self.res, self.res)[::-1]

    def color(self) -> np.ndarray:
        """(res, res, 4) float32 colour of the last shaded frame, row 0 at the top."""
        if self.mode != "shaded":
            raise ValueError("a depth-mode frame has no colour")
        raw = self._fbo.read(components=4, dtype="f4")
        return np.frombuffer(raw, np.float32).reshape(self.res, self.res, 4)[::-1]


_FORWARD_VS = """
#version 330
uniform mat4 view_proj;
in vec3 in_pos;
in vec3 in_nrm;
in int in_obj;
out vec3 v_pos;
out vec3 v_nrm;
flat out int v_obj;
void main() {
    v_pos = in_pos;
    v_nrm = in_nrm;
    v_obj = in_obj;
    gl_Position = view_proj * vec4(in_pos, 1.0);
}
"""

# rasterizer.shading's model; N_OBJ material rows, N_EM emitters (arrays of at least 1),
# defined in front of it (ForwardPeer).
_FORWARD_FS = """
#define PI 3.14159265358979
uniform vec3 eye;
uniform vec3 ambient_light;
uniform vec3 albedo[N_OBJ];
uniform vec3 specular[N_OBJ];
uniform float exponent[N_OBJ];
uniform vec3 emission[N_OBJ];
uniform int e_kind[N_EM_ARRAY];     // 0 point, 1 spot, 2 directional, 3 rect-light patch
uniform vec3 e_pos[N_EM_ARRAY];     // position, or unit direction towards a directional light
uniform vec3 e_power[N_EM_ARRAY];   // intensity (W/sr), or irradiance
uniform vec3 e_axis[N_EM_ARRAY];    // spot axis / patch normal
uniform vec3 e_cone[N_EM_ARRAY];    // cos(cutoff), cutoff, 1/(cutoff - beam)
in vec3 v_pos;
in vec3 v_nrm;
flat in int v_obj;
out vec4 frag;
void main() {
    int m = v_obj;
    vec3 n = normalize(v_nrm);
    vec3 c = ambient_light * albedo[m] + (gl_FrontFacing ? emission[m] : vec3(0.0));
    vec3 v = eye - v_pos;
    if (dot(n, v) > 0.0) {  // one-sided BSDF
        v = normalize(v);
        bool has_spec = any(greaterThan(specular[m], vec3(0.0)));
        float norm_spec = (exponent[m] + 8.0) / (8.0 * PI);
        for (int e = 0; e < N_EM; ++e) {
            vec3 l;
            float scale = 1.0;
            if (e_kind[e] == 2) {
                l = e_pos[e];
            } else {
                l = e_pos[e] - v_pos;
                float r2 = dot(l, l);
                if (r2 == 0.0) continue;
                l *= inversesqrt(r2);
                scale = 1.0 / r2;
                if (e_kind[e] == 1) {
                    float cos_t = -dot(l, e_axis[e]);
                    if (cos_t <= e_cone[e].x) continue;
                    if (e_cone[e].z > 0.0) {
                        // GLSL's acos is loose (~3e-5 rad on llvmpipe): atan of (sin, cos),
                        // then one Newton step on cos(angle) = cos_t
                        float angle = atan(length(cross(l, e_axis[e])), cos_t);
                        angle += (cos(angle) - cos_t) / max(sin(angle), 1e-6);
                        scale *= min((e_cone[e].y - angle) * e_cone[e].z, 1.0);
                    }
                } else if (e_kind[e] == 3) {
                    float cos_e = -dot(l, e_axis[e]);
                    if (cos_e <= 0.0) continue;
                    scale *= cos_e;
                }
            }
            float cos_i = dot(n, l);
            if (cos_i <= 0.0) continue;
            float lobe = 0.0;
            if (has_spec) {
                vec3 h = l + v;
                float hl = length(h);
                float cos_h = hl > 0.0 ? max(0.0, dot(n, h) / hl) : 0.0;
                lobe = norm_spec * pow(cos_h, exponent[m]);
            }
            c += (albedo[m] / PI + specular[m] * lobe) * e_power[e] * (scale * cos_i);
        }
    }
    frag = vec4(c, 1.0);
}
"""


class ForwardPeer(_Context):
    """penumbra's `forward` frame of `scene` (module doc) in its own GL context.

    area_samples: samples per rect light, as the technique's parameter (default 16).
    Scenes with an environment are refused (ValueError): the peer has no image-based
    lighting or background."""

    def __init__(self, scene, area_samples: int = 16):
        from rasterizer.geometry import camera_matrices, scene_geometry
        from rasterizer.shading import build_emitters

        if scene.environment is not None:
            raise ValueError(f"{scene.name}: the llvmpipe peer draws no environment (image-based lighting)")
        cam = scene.camera
        self.width, self.height = cam.width, cam.height
        geo = scene_geometry(scene)
        view, proj = camera_matrices(cam)
        em = build_emitters(scene.lights, area_samples)
        n_obj, n_em = len(geo.albedo), len(em.kind)
        self.triangles = int(len(geo.triangles))
        self.ctx = ctx = _context()
        try:
            fs = (f"#version 330\n#define N_OBJ {n_obj}\n#define N_EM {n_em}\n#define N_EM_ARRAY {max(n_em, 1)}\n"
                  + _FORWARD_FS)
            self._prog = prog = ctx.program(vertex_shader=_FORWARD_VS, fragment_shader=fs)
            uniforms = {
                "view_proj": _mat(proj @ view), "eye": _f4(cam.origin), "ambient_light": _f4(scene.ambient),
                "albedo": _f4(geo.albedo), "specular": _f4(geo.specular), "exponent": _f4(geo.exponent),
                "emission": _f4(geo.emission),
            }
            if n_em:
                uniforms.update({
                    "e_kind": np.ascontiguousarray(em.kind, np.int32).tobytes(), "e_pos": _f4(em.pos),
                    "e_power": _f4(em.power), "e_axis": _f4(em.axis), "e_cone": _f4(em.cone),
                })
            for name, data in uniforms.items():
                if name in prog:  # the GLSL compiler drops unused uniforms
                    prog[name].write(data)
            self._buffers = [ctx.buffer(_f4(geo.positions)), ctx.buffer(_f4(geo.normals)),
                             ctx.buffer(np.ascontiguousarray(geo.vertex_object, np.int32).tobytes())]
            self._ibo = ctx.buffer(np.ascontiguousarray(geo.triangles, np.int32).tobytes())
            attrs = [(self._buffers[0], "3f", "in_pos"), (self._buffers[1], "3f", "in_nrm"),
                     (self._buffers[2], "1i", "in_obj")]
            self._vao = ctx.vertex_array(prog, attrs, self._ibo, index_element_size=4)
            self._color = ctx.renderbuffer((self.width, self.height), components=4, dtype="f4")
            self._depth = ctx.depth_renderbuffer((self.width, self.height))
            self._fbo = ctx.framebuffer(color_attachments=[self._color], depth_attachment=self._depth)
        except BaseException:
            ctx.release()
            raise

    def frame(self) -> np.ndarray:
        """Clear, draw, finish, read back: (H, W, 3) float32 linear RGB, row 0 at the top
        (a view of the read-back RGBA array)."""
        import moderngl

        ctx = self.ctx
        self._fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        ctx.disable(moderngl.CULL_FACE)  # penumbra's camera pass culls nothing
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        self._fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self._vao.render(moderngl.TRIANGLES)
        ctx.finish()
        rgba = np.frombuffer(self._fbo.read(components=4, dtype="f4"), np.float32)
        return rgba.reshape(self.height, self.width, 4)[::-1, :, :3]


_QUAD_VS = """
#version 330
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""

_SHADOW_FS = """
#version 330
uniform sampler2DShadow shadow_map;
uniform sampler2D coords;   // per output texel: (s, t, D_ref)
out vec4 frag;
void main() {
    vec3 c = texelFetch(coords, ivec2(gl_FragCoord.xy), 0).xyz;
    frag = vec4(texture(shadow_map, c), 0.0, 0.0, 1.0);
}
"""


def shadow_compare(depth: np.ndarray, coords: np.ndarray, linear: bool = True) -> np.ndarray:
    """OpenGL's depth-compare lookup through llvmpipe: depth (R, C) float32 window depths
    (row 0 the map's first row, as penumbra stores it: texture coordinate t = row / R),
    coords (K, 3) (s, t, D_ref) → (K,) float32 `texture(sampler2DShadow, …)` with compare
    func LEQUAL and LINEAR (or NEAREST) filtering, CLAMP_TO_EDGE. Keep the samples
    inside the map: penumbra's border is depth 1, GL's edge clamp repeats the edge."""
    import moderngl

    coords = np.ascontiguousarray(coords, np.float32).reshape(-1, 3)
    k = len(coords)
    width = min(k, 1024) or 1
    height = -(-k // width) or 1
    grid = np.zeros((height * width, 3), np.float32)
    grid[:k] = coords
    ctx = _context()
    try:
        tex = ctx.depth_texture(depth.shape[::-1], np.ascontiguousarray(depth, np.float32).tobytes())
        tex.compare_func = "<="
        f = moderngl.LINEAR if linear else moderngl.NEAREST
        tex.filter = (f, f)
        tex.repeat_x = tex.repeat_y = False
        src = ctx.texture((width, height), 3, grid.tobytes(), dtype="f4")
        src.filter = (moderngl.NEAREST, moderngl.NEAREST)
        out = ctx.texture((width, height), 4, dtype="f4")
        fbo = ctx.framebuffer(color_attachments=[out])
        prog = ctx.program(vertex_shader=_QUAD_VS, fragment_shader=_SHADOW_FS)
        prog["shadow_map"].value, prog["coords"].value = 0, 1
        tex.use(0)
        src.use(1)
        quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], np.float32).tobytes())
        vao = ctx.vertex_array(prog, [(quad, "2f", "in_pos")])
        fbo.use()
        ctx.viewport = (0, 0, width, height)
        vao.render(moderngl.TRIANGLE_STRIP)
        got = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(height * width, 4)
        return got[:k, 0].copy()
    finally:
        ctx.release()


def _seconds(fn, settle: float = 0.0) -> float:
    """Seconds fn() takes, after busy-waiting `settle` seconds (module doc)."""
    start = time.perf_counter() + settle
    while time.perf_counter() < start:
        pass
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def compare_raster(res: int = 1024, repeats: int = 10, cases=None, modes=None, progress=None) -> list[dict]:
    """harness.bench.bench_raster's rows with the peer beside them, frames alternating.

    Each repeat runs penumbra's frame (bench_raster with one repeat: its own warm-up
    frame on fresh buffers, then the timed one) and then one peer frame (after SETTLE_S,
    module doc); the peer frame is warmed up once first. A row is bench_raster's
    (ms_median, ms_min, fragments_per_s over these repeats) plus peer (the renderer),
    peer_ms_median, peer_ms_min and peer_ratio = penumbra ms_median / peer_ms_median."""
    from . import bench

    ok, renderer = available()
    if not ok:
        raise RuntimeError(renderer)
    rows = []
    for case in cases or bench.CASES:
        for mode in modes or bench.MODES:
            with RasterPeer(case, mode, res) as peer:
                peer.frame()  # warm-up
                ours, theirs = [], []
                for _ in range(repeats):
                    ours.append(bench.bench_raster(res, 1, [case], [mode])[0])
                    theirs.append(_seconds(peer.frame, SETTLE_S))
            times = [r["ms_median"] for r in ours]
            row = dict(ours[0])
            median = statistics.median(times)
            peer_ms = statistics.median(theirs) * 1e3
            row.update(ms_median=median, ms_min=min(times), fragments_per_s=row["fragments"] / (median / 1e3),
                       repeats=repeats, peer=renderer, peer_ms_median=peer_ms, peer_ms_min=min(theirs) * 1e3,
                       peer_ratio=median / peer_ms)
            rows.append(row)
            if progress:
                progress(row)
    return rows


def compare_forward(res: int = 512, repeats: int = 10, scene_name: str = "box_on_plane") -> dict:
    """penumbra's forward render of `scene_name` at res² (rasterizer.render, the frame
    as `penumbra render` makes it) against ForwardPeer's frame (after SETTLE_S, module
    doc), alternating, after one warm-up of each: {case: "forward (llvmpipe)", scene,
    res, params, ms_median and ms_min (the peer's), penumbra_ms_median, peer (the
    renderer), peer_ratio = penumbra / peer, repeats}."""
    from rasterizer import render
    from scenes import load

    ok, renderer = available()
    if not ok:
        raise RuntimeError(renderer)
    scene = load(scene_name, width=res, height=res)
    ours, theirs = [], []
    with ForwardPeer(scene) as peer:
        render(scene, "forward", {})
        peer.frame()
        for _ in range(repeats):
            ours.append(_seconds(lambda: render(scene, "forward", {})))
            theirs.append(_seconds(peer.frame, SETTLE_S))
    ms, pen = statistics.median(theirs) * 1e3, statistics.median(ours) * 1e3
    return {"case": "forward (llvmpipe)", "scene": scene_name, "res": res, "params": {}, "ms_median": ms,
            "ms_min": min(theirs) * 1e3, "penumbra_ms_median": pen, "peer": renderer,
            "peer_ratio": pen / ms, "repeats": repeats}


__all__ = ["INSTALL_HINT", "ForwardPeer", "RasterPeer", "available", "compare_forward", "compare_raster",
           "shadow_compare"]
