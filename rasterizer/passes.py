"""Passes shared by the techniques: the camera's visibility pass, the surface
(G-buffer) pass, Phong lighting and image-based lighting (rasterizer.ibl) per shading
mode, the background, and frame assembly.

Every technique's frame has the same skeleton (`open_frame` … `close_frame`):

1. camera pass (`open_frame` → CameraPass): setup, ibl, raster, interpolate, shade —
   the visible fragments with their unshadowed ambient, emission and direct light;
2. per-light shadow factors (K, L) float32 in [0, 1]: a *shadow provider*'s job — a
   technique's `shadow_factors(c, params)`, or `no_shadows` for one without;
3. reflected radiance on mirror fragments: a *reflection provider*'s job (the
   environment-map and mirror techniques, rasterizer.reflect);
4. shading and assembly (`close_frame`): background, radiance (by default
   `lit`: ambient + emission + Σ shadow·direct), the Frame."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Optional, Union

import numpy as np

from scenes.model import Scene

from . import ibl
from .frame import Frame, PassLog, PassMemo
from .framebuffer import Framebuffer
from .geometry import SceneGeometry, camera_matrices, camera_rays, scene_geometry
from .interpolate import Fragments
from .pipeline import VisBuffer, draw
from .shading import Emitters, build_emitters, combine, direct_radiance, surface_terms
from .state import Cull, PipelineState
from .texture_sampling import sample_albedo, sample_equirect
from .textures import TextureSet, texture_set

SHADING_MODES = ("flat", "gouraud", "phong")


@dataclass(frozen=True, eq=False)
class View:
    """The scene prepared for rendering from its camera. memo: the pass results shared
    with other renders of the same scene (a sweep), or None; probe: the environment's
    image-based lighting (None without an environment); textures: the albedo textures
    with their mip pyramids (None without)."""

    scene: Scene
    geo: SceneGeometry
    view: np.ndarray
    proj: np.ndarray
    emitters: Emitters
    memo: Optional[PassMemo] = None
    probe: Optional[ibl.Probe] = None
    textures: Optional[TextureSet] = None

    @property
    def view_proj(self) -> np.ndarray:
        return self.proj @ self.view

    @property
    def eye(self) -> np.ndarray:
        return np.asarray(self.scene.camera.origin, np.float64)


@dataclass(frozen=True, eq=False)
class Surface:
    """The camera's visible surfaces, per covered pixel (K fragments, row-major).

    position, normal (K, 3) float64 world (normal: unit shading normal); object (K,) int32;
    ambient (K, 3) float32 unshadowed radiance: scene.ambient × albedo + the
    environment's image-based lighting; emission (K, 3) float32; direct (K, L, 3) float32
    unshadowed radiance per scene light; all computed with the selected shading mode;
    albedo: the fragments' diffuse albedo (textured or not)."""

    frags: Fragments
    position: np.ndarray
    normal: np.ndarray
    object: np.ndarray
    ambient: np.ndarray
    emission: np.ndarray
    direct: np.ndarray
    albedo: "Albedo"


@dataclass(frozen=True, eq=False)
class Albedo:
    """The diffuse albedo of K fragments: row (K,) int32 into table (R, 3) float64.
    Untextured (textured None): table is the geometry's material table and row the
    fragments' material rows. With textures: the K fragments' texels follow the O
    material rows (table (O + K, 3)), textured (K,) bool says which fragments use theirs."""

    table: np.ndarray
    row: np.ndarray
    textured: Optional[np.ndarray] = None

    @property
    def values(self) -> np.ndarray:
        """(K, 3) float64 albedo per fragment."""
        return self.table[self.row]


def fragment_albedo(v: "View", frags: Fragments, obj: np.ndarray, clip: Optional[np.ndarray] = None,
                    work=None) -> Albedo:
    """The albedo of fragments of v.geo's triangles with material rows obj (K,): their
    textures sampled (rasterizer.textures.sample_albedo) where their objects have one.
    clip (4, 4): clip-from-world of the draw that made the fragments (default the
    camera's), which the level of detail needs; work: counts one texture tap per
    textured fragment."""
    g = v.geo
    if v.textures is None:
        return Albedo(g.albedo, obj)
    texel, taps = sample_albedo(v.textures, g.tri_texture, frags.pixels, frags.tri, frags.bary, frags.shape,
                                g.triangles, g.uvs, g.positions, v.view_proj if clip is None else clip)
    if not taps.any():
        return Albedo(g.albedo, obj)
    if work is not None:
        work.add(texture_taps=int(taps.sum()))
    rows = np.where(taps, len(g.albedo) + np.arange(len(frags)), obj).astype(np.int32)
    return Albedo(np.concatenate([g.albedo, texel]), rows, taps)


def prepare(scene: Scene, log: PassLog, area_samples: int = 16, memo: Optional[PassMemo] = None) -> View:
    """Camera matrices, the scene's world-space geometry, its emitters and (pass "ibl")
    its environment's lighting probe. With a memo (which must belong to this scene) the
    passes below reuse what an earlier render of the scene computed from the same inputs.
    Pass "textures" uploads the albedo textures (their mip pyramids)."""
    if memo is not None and memo.scene is not scene:
        raise ValueError("the pass memo belongs to another scene")

    def build():
        view, proj = camera_matrices(scene.camera)
        return View(scene, scene_geometry(scene), view, proj, build_emitters(scene.lights, area_samples))

    if memo is None:
        with log.run("setup"):
            v = build()
    else:
        v = dataclasses.replace(memo.pass_result(log, "setup", (area_samples,), build), memo=memo)
    v = dataclasses.replace(v, probe=_probe(v, log))
    return dataclasses.replace(v, textures=_upload_textures(v, log))


def _upload_textures(v: View, log: PassLog) -> Optional[TextureSet]:
    """The scene's albedo textures packed with their mip pyramids (what glTexImage2D
    and glGenerateMipmap do), once per scene with a memo; None without textures."""
    if not v.geo.textured:
        log.skip("textures", "scene has no albedo texture")
        return None
    build = lambda: texture_set(v.geo.textures)  # noqa: E731
    if v.memo is not None:
        return v.memo.pass_result(log, "textures", (), build)
    with log.run("textures"):
        return build()


def _probe(v: View, log: PassLog) -> Optional[ibl.Probe]:
    """The environment's SH irradiance and prefiltered maps (for the exponents of the
    scene's Blinn-Phong materials), once per scene with a memo; None without one."""
    env = v.scene.environment
    if env is None:
        log.skip("ibl", "scene has no environment")
        return None
    build = lambda: ibl.build_probe(env.image, ibl.specular_exponents(v.geo.specular, v.geo.exponent))  # noqa: E731
    if v.memo is not None:
        return v.memo.pass_result(log, "ibl", (), build, ibl.REASON)
    with log.run("ibl"):
        probe = build()
    log.note(ibl.REASON)
    return probe


def _view_key(v: View) -> tuple:
    """What a camera-side pass depends on besides the scene: the matrices, emitters and probe."""
    return (v.view.tobytes(), v.proj.tobytes(), v.emitters.n_lights, id(v.emitters), id(v.probe), id(v.textures))


def camera_pass(v: View, log: PassLog) -> tuple[Framebuffer, VisBuffer]:
    """Depth-tested visibility pass of all geometry from the camera. Nothing is culled:
    open shapes (planes) are visible from both sides, and the one-sided shading treats
    back faces as Mitsuba does. With a memo the framebuffer is a copy (later draws of
    the technique write into it)."""
    def draw_all():
        cam = v.scene.camera
        fb = Framebuffer.create(cam.width, cam.height)
        vis = draw(fb, v.geo.positions, v.geo.triangles, v.view_proj, PipelineState(cull=Cull.NONE), work=log.work)
        return fb, vis

    if v.memo is None:
        with log.run("raster"):
            return draw_all()
    fb, vis = v.memo.pass_result(log, "raster", (v.view.tobytes(), v.proj.tobytes()), draw_all)
    return Framebuffer(fb.color.copy(), fb.depth.copy(), fb.stencil.copy()), vis


def _per_mode(v: View, frags: Fragments, pos, nrm, obj, shading: str, evaluate,
              albedo: Optional[Albedo] = None) -> np.ndarray:
    """(K, ...) float32 values of evaluate(positions, unit normals, material rows, albedo
    rows, albedo table, specular table) → (N, ...), per fragment (Phong), per vertex and
    interpolated (Gouraud) or per face (flat).

    Textured fragments (albedo.textured) in Gouraud and flat shading: OpenGL's texture
    modulation with a separate specular colour (glLightModel's SEPARATE_SPECULAR_COLOR):
    the texel multiplies the diffuse term evaluated for albedo 1, the specular term is
    added unmodulated (OpenGL 4.6 compatibility profile, §16.1 and §2.14.1)."""
    g = v.geo
    if shading == "phong":
        a = albedo if albedo is not None else Albedo(g.albedo, obj)
        return evaluate(pos, nrm, obj, a.row, a.table, g.specular)

    def per_vertex_or_face(albedo_table, specular):
        if shading == "gouraud":
            m = g.vertex_object
            return frags.interpolate(g.triangles, evaluate(g.positions, g.normals, m, m, albedo_table, specular))
        m = g.tri_object
        return frags.per_triangle(evaluate(g.positions[g.triangles].mean(axis=1), g.face_normals, m, m,
                                           albedo_table, specular))

    if albedo is None or albedo.textured is None:
        return per_vertex_or_face(g.albedo, g.specular)
    textured = g.object_texture >= 0
    base = per_vertex_or_face(np.where(textured[:, None], 0.0, g.albedo), g.specular)
    diffuse = per_vertex_or_face(textured[:, None] * np.ones((1, 3)), np.zeros_like(g.specular))
    texel = albedo.values.reshape((len(frags),) + (1,) * (base.ndim - 2) + (3,))
    return (base + texel * diffuse).astype(np.float32)


def direct_lighting(v: View, frags: Fragments, pos, nrm, obj, shading: str, eye=None,
                    albedo: Optional[Albedo] = None) -> np.ndarray:
    """(K, L, 3) direct radiance towards `eye` (default the camera) with flat (per face),
    Gouraud (per vertex) or Phong (per fragment) evaluation of the same illumination
    model; albedo: the fragments' (default their materials')."""
    g, eye = v.geo, v.eye if eye is None else eye
    return _per_mode(v, frags, pos, nrm, obj, shading, lambda p, n, m, rows, table, spec: direct_radiance(
        p, n, eye, m, table, spec, g.exponent, v.emitters, rows=rows), albedo)


def _ibl(v: View, frags: Fragments, pos, nrm, obj, shading: str, eye, work=None,
         albedo: Optional[Albedo] = None) -> np.ndarray:
    """(K, 3) float32 image-based radiance towards `eye` in the shading mode (zeros
    without an environment)."""
    if v.probe is None:
        return np.zeros((len(pos), 3), np.float32)
    g = v.geo
    return _per_mode(v, frags, pos, nrm, obj, shading, lambda p, n, m, rows, table, spec: ibl.radiance(
        v.probe, p, n, eye, m, table, spec, g.exponent, work, rows=rows), albedo)


def shade_terms(v: View, frags: Fragments, pos, nrm, obj, shading: str, eye: np.ndarray, work=None,
                clip: Optional[np.ndarray] = None):
    """The unshadowed terms towards `eye` (3,) (the camera, or a mirror's virtual eye) of
    fragments at pos, nrm (K, 3) with material rows obj (K,): ambient (K, 3) (scene
    ambient × albedo + image-based lighting), emission (K, 3) and direct (K, L, 3) float32,
    and their Albedo (textures sampled: fragment_albedo, with the draw's clip (4, 4)).
    One fused pass (shading.surface_terms) evaluates them, with the direct light per
    fragment for Phong shading; Gouraud and flat shading fill it per vertex or face.
    work: a frame.Work counting the K fragments shaded and the texture lookups."""
    g = v.geo
    if work is not None:
        work.add(fragments_shaded=len(frags))
    albedo = fragment_albedo(v, frags, obj, clip, work)
    ibl_rad = None if v.probe is None else _ibl(v, frags, pos, nrm, obj, shading, eye, work, albedo)
    ambient, emission, direct = surface_terms(
        frags.tri, pos, nrm, eye, obj, g.face_normals, v.scene.ambient, albedo.table, g.specular, g.exponent,
        g.emission, v.emitters, ibl_rad, with_direct=shading == "phong", rows=albedo.row)
    if shading != "phong":
        direct = direct_lighting(v, frags, pos, nrm, obj, shading, eye, albedo)
    return ambient, emission, direct, albedo


def surface(v: View, vis: VisBuffer, shading: str, log: PassLog) -> Surface:
    """Interpolate the G-buffer and evaluate unshadowed lighting, direct and image-based
    (passes "interpolate" and "shade"; with a memo both are reused for the same view,
    emitters, probe and shading)."""
    if v.memo is None:
        return _surface(v, vis, shading, log)
    key = (id(vis), shading) + _view_key(v)
    g = v.memo.pass_result(log, "interpolate", key, lambda: _gbuffer(v, vis, shading))
    return v.memo.pass_result(log, "shade", key, lambda: _shade(v, *g, shading, log))


def _gbuffer(v: View, vis: VisBuffer, shading: str):
    frags = Fragments(vis)
    return (frags,) + fragment_attributes(v, frags, shading)


def fragment_attributes(v: View, frags: Fragments, shading: str):
    """World position (K, 3) float64, unit shading normal (K, 3) float64 (the face's for
    flat shading, else the interpolated vertex normals) and material row (K,) int32 of
    fragments of v.geo's triangles, in one pass (Fragments.attributes)."""
    g = v.geo
    return frags.attributes(g.triangles, g.positions, g.normals, g.face_normals, g.tri_object, shading == "flat")


def geometric_normals(v: View, s: Surface) -> np.ndarray:
    """(K, 3) float64 contiguous unit geometric (face) normals of the camera fragments
    (a parallel gather: numpy's fancy indexing took a tenth of a shadow-map frame)."""
    return s.frags.per_triangle(np.ascontiguousarray(v.geo.face_normals, np.float64))


def _shade(v: View, frags: Fragments, pos, nrm, obj, shading: str, log: PassLog) -> Surface:
    return Surface(frags, pos, nrm, obj, *shade_terms(v, frags, pos, nrm, obj, shading, v.eye, log.work))


def _surface(v: View, vis: VisBuffer, shading: str, log: PassLog) -> Surface:
    with log.run("interpolate"):
        g = _gbuffer(v, vis, shading)
    with log.run("shade"):
        return _shade(v, *g, shading, log)


def background(v: View, log: PassLog) -> np.ndarray:
    """(H, W, 3) float32 radiance of the environment along the camera rays (zeros when
    the scene has none)."""
    cam = v.scene.camera
    if v.scene.environment is None:
        log.skip("background", "scene has no environment")
        return np.zeros((cam.height, cam.width, 3), np.float32)
    def look():
        log.work.add(texture_taps=cam.width * cam.height)  # one environment lookup per camera ray
        return sample_equirect(v.scene.environment.image, camera_rays(cam))

    if v.memo is None:
        with log.run("background"):
            return look()
    return v.memo.pass_result(log, "background", (), look)


def assemble(v: View, s: Surface, radiance: np.ndarray, bg: np.ndarray, depth: np.ndarray,
             shadow: np.ndarray, technique: str, params: dict, shading: str, log: PassLog,
             reflected: np.ndarray | None = None) -> Frame:
    """Frame from per-fragment radiance (K, 3), background (H, W, 3) and shadow (K, L)."""
    color, object_id, position, normal, shadow_img = s.frags.frame_planes(
        radiance, bg, s.object, s.position, s.normal, np.asarray(shadow).reshape(len(s.frags), v.emitters.n_lights))
    return Frame(
        color=color,
        depth=depth.copy(),
        object_id=object_id,
        position=position,
        normal=normal,
        shadow=shadow_img,
        technique=technique,
        params=dict(params),
        shading=shading,
        time_s=log.totals(),
        passes=list(log.passes),
        reflected=reflected,
        work=log.work_counts(),
    )


def lit(s: Surface, shadow: np.ndarray | None = None) -> np.ndarray:
    """(K, 3) float32 radiance: ambient (with the unshadowed image-based lighting) +
    emission + shadowed direct light."""
    return combine(s.ambient, s.direct, shadow, s.emission)


# ----------------------------------------------------------------------------- skeleton


@dataclass(frozen=True, eq=False)
class CameraPass:
    """The opening every technique's frame shares (module doc, step 1).

    log: the render's PassLog, which the later passes append to; view: the View the
    camera pass was drawn with; fb: its Framebuffer — depth (H, W) float32 the later
    draws test against, stencil (H, W) uint8 and color (H, W, 4) float32 free for the
    technique's draws; surface: the Surface of its K visible fragments."""

    log: PassLog
    view: View
    fb: Framebuffer
    surface: Surface

    def unshadowed(self) -> np.ndarray:
        """(K, L) float32 ones: every light reaches every fragment."""
        return np.ones((len(self.surface.frags), self.view.emitters.n_lights), np.float32)


def open_frame(scene: Scene, shading: str, area_samples: int = 16, memo: Optional[PassMemo] = None,
               adapt: Optional[Callable[[View], View]] = None) -> CameraPass:
    """Passes setup, ibl (prepare), raster (camera_pass), interpolate and shade (surface)
    of a new render. adapt: View → View applied before the camera pass (a technique's own
    projection, e.g. shadow_volume's far plane at infinity)."""
    log = PassLog()
    v = prepare(scene, log, area_samples, memo)
    if adapt is not None:
        v = adapt(v)
    fb, vis = camera_pass(v, log)
    return CameraPass(log, v, fb, surface(v, vis, shading, log))


#: A shadow provider: (CameraPass, params) → (K, L) float32 shadow factors of the camera
#: fragments, logging its own passes (each shadow technique's `shadow_factors`).
ShadowProvider = Callable[[CameraPass, dict], np.ndarray]


def shadowed_frame(technique: str, shadows: ShadowProvider, scene: Scene, params: dict, shading: str,
                   memo: Optional[PassMemo] = None) -> Frame:
    """The frame of a shadow technique with the default camera pass and shading:
    open_frame, shadows(c, params), close_frame (ambient + emission + Σ shadow·direct)."""
    c = open_frame(scene, shading, params["area_samples"], memo)
    return close_frame(c, technique, params, shading, shadows(c, params))


def no_shadows(c: CameraPass, reason: str) -> np.ndarray:
    """The shadow step of a technique without shadows: (K, L) float32 ones, and the
    "shadow" pass logged as skipped for `reason`."""
    c.log.skip("shadow", reason)
    return c.unshadowed()


Radiance = Union[np.ndarray, Callable[[], np.ndarray]]


def close_frame(c: CameraPass, technique: str, params: dict, shading: str, shadow: np.ndarray,
                radiance: Optional[Radiance] = None, *, lighting: str = "", depth: np.ndarray | None = None,
                reflected: np.ndarray | None = None, bg: np.ndarray | None = None) -> Frame:
    """The closing every technique's frame shares (module doc, step 4): the background
    (pass "background", unless `bg` (H, W, 3) float32 was looked up earlier), the
    radiance, the Frame.

    shadow: (K, L) float32 factors (1 = lit); radiance: (K, 3) float32, or a function
    returning it called after the background, by default lit(c.surface, shadow);
    lighting: when given, the radiance is computed in a pass "lighting" with this reason;
    depth: (H, W) float32 window depth of the frame (default: the camera pass's);
    reflected: (H, W, 3) float32 radiance along the mirrors' reflection, or None."""
    if bg is None:
        bg = background(c.view, c.log)
    if radiance is None:
        radiance = lambda: lit(c.surface, shadow)  # noqa: E731
    if lighting:
        with c.log.run("lighting"):
            radiance = radiance() if callable(radiance) else radiance
        c.log.note(lighting)
    elif callable(radiance):
        radiance = radiance()
    return assemble(c.view, c.surface, radiance, bg, c.fb.depth if depth is None else depth, shadow, technique,
                    params, shading, c.log, reflected)
