"""Passes shared by the techniques: the camera's visibility pass, the surface
(G-buffer) pass, Phong lighting per shading mode, the background, and frame assembly."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.model import Scene

from .frame import Frame, PassLog
from .framebuffer import Framebuffer
from .geometry import SceneGeometry, camera_matrices, camera_rays, scene_geometry
from .interpolate import Fragments
from .pipeline import VisBuffer, draw
from .shading import Emitters, build_emitters, combine, direct_radiance
from .state import Cull, PipelineState
from .textures import sample_equirect

SHADING_MODES = ("flat", "gouraud", "phong")


@dataclass(frozen=True, eq=False)
class View:
    """The scene prepared for rendering from its camera."""

    scene: Scene
    geo: SceneGeometry
    view: np.ndarray
    proj: np.ndarray
    emitters: Emitters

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
    ambient (K, 3) and emission (K, 3) float32; direct (K, L, 3) float32 unshadowed
    radiance per scene light, computed with the selected shading mode."""

    frags: Fragments
    position: np.ndarray
    normal: np.ndarray
    object: np.ndarray
    ambient: np.ndarray
    emission: np.ndarray
    direct: np.ndarray


def prepare(scene: Scene, log: PassLog, area_samples: int = 16) -> View:
    with log.run("setup"):
        view, proj = camera_matrices(scene.camera)
        return View(scene, scene_geometry(scene), view, proj, build_emitters(scene.lights, area_samples))


def camera_pass(v: View, log: PassLog) -> tuple[Framebuffer, VisBuffer]:
    """Depth-tested visibility pass of all geometry from the camera. Nothing is culled:
    open shapes (planes) are visible from both sides, and the one-sided shading treats
    back faces as Mitsuba does."""
    with log.run("raster"):
        cam = v.scene.camera
        fb = Framebuffer.create(cam.width, cam.height)
        vis = draw(fb, v.geo.positions, v.geo.triangles, v.view_proj, PipelineState(cull=Cull.NONE))
    return fb, vis


def _lighting(v: View, frags: Fragments, pos, nrm, obj, shading: str) -> np.ndarray:
    """(K, L, 3) direct radiance with flat (per face), Gouraud (per vertex) or Phong (per
    fragment) evaluation of the same illumination model."""
    g = v.geo
    if shading == "phong":
        return direct_radiance(pos, nrm, v.eye, obj, g.albedo, g.specular, g.exponent, v.emitters)
    if shading == "gouraud":
        per_vertex = direct_radiance(g.positions, g.normals, v.eye, g.vertex_object, g.albedo, g.specular,
                                     g.exponent, v.emitters)
        return frags.interpolate(g.triangles, per_vertex)
    centroids = g.positions[g.triangles].mean(axis=1)
    per_face = direct_radiance(centroids, g.face_normals, v.eye, g.tri_object, g.albedo, g.specular,
                               g.exponent, v.emitters)
    return frags.per_triangle(per_face)


def surface(v: View, vis: VisBuffer, shading: str, log: PassLog) -> Surface:
    """Interpolate the G-buffer and evaluate unshadowed lighting."""
    g = v.geo
    with log.run("interpolate"):
        frags = Fragments(vis)
        pos = frags.interpolate(g.triangles, g.positions, np.float64)
        obj = g.tri_object[frags.tri]
        if shading == "flat":
            nrm = g.face_normals[frags.tri]
        else:
            nrm = frags.interpolate(g.triangles, g.normals, np.float64, unit=True)
    with log.run("shade"):
        direct = _lighting(v, frags, pos, nrm, obj, shading)
        ambient = (np.asarray(v.scene.ambient) * g.albedo[obj]).astype(np.float32)
        facing = np.einsum("kc,kc->k", g.face_normals[frags.tri], v.eye - pos) > 0
        emission = (g.emission[obj] * facing[:, None]).astype(np.float32)
    return Surface(frags, pos, nrm, obj, ambient, emission, direct)


def background(v: View, log: PassLog) -> np.ndarray:
    """(H, W, 3) float32 radiance of the environment along the camera rays (zeros when
    the scene has none)."""
    cam = v.scene.camera
    if v.scene.environment is None:
        log.skip("background", "scene has no environment")
        return np.zeros((cam.height, cam.width, 3), np.float32)
    with log.run("background"):
        return sample_equirect(v.scene.environment.image, camera_rays(cam))


def assemble(v: View, s: Surface, radiance: np.ndarray, bg: np.ndarray, depth: np.ndarray,
             shadow: np.ndarray, technique: str, params: dict, shading: str, log: PassLog,
             reflected: np.ndarray | None = None) -> Frame:
    """Frame from per-fragment radiance (K, 3), background (H, W, 3) and shadow (K, L)."""
    f = s.frags
    color = bg.copy()
    color.reshape(-1, 3)[f.pixels] = radiance
    h, w = f.shape
    shadow_img = np.ones((v.emitters.n_lights, h * w), np.float32)
    shadow_img[:, f.pixels] = shadow.T
    return Frame(
        color=color,
        depth=depth.copy(),
        object_id=f.scatter(s.object.astype(np.int32), fill=-1),
        position=f.scatter(s.position.astype(np.float32)),
        normal=f.scatter(s.normal.astype(np.float32)),
        shadow=shadow_img.reshape(-1, h, w),
        technique=technique,
        params=dict(params),
        shading=shading,
        time_s=log.totals(),
        passes=list(log.passes),
        reflected=reflected,
    )


def lit(s: Surface, shadow: np.ndarray | None = None) -> np.ndarray:
    """(K, 3) float32 radiance: ambient + emission + shadowed direct light."""
    return combine(s.ambient + s.emission, s.direct, shadow)
