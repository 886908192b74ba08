"""`mirror`: planar mirrors with the stencil buffer, recursive to `depth` levels.

The lecture's steps (镜像, 多个镜子), as in Kilgard's "Improving Shadows and
Reflections via the Stencil Buffer" (NVIDIA, 1999) and McReynolds & Blythe, "Advanced
Graphics Programming Using OpenGL" §17.1 (planar reflections, recursion with stencil
levels):

1. Draw the scene without mirror reflections: the camera pass of all geometry (the
   mirrors' own pixels come from drawing them; mirror materials have albedo 0).
2. For each planar mirror (mirror reflectance > 0 and Mesh.plane() not None) at level
   k (stencil ref k − 1 marks the pixels of the parent level):
   a. mark its visible pixels: draw the mirror, stencil EQUAL k − 1 → INCR (= k),
      depth LEQUAL (its own depth from the level's scene draw), back faces culled;
   b. clear depth where stencil == k (a far-depth clear restricted to the stencil
      test; done on the depth plane with the stencil mask, as glClear under a
      stencil-tested full-screen far quad would);
   c. draw the reflected world with model M' = M·R (R = transforms.reflection of the
      mirror's plane, M the parent's reflection so far), stencil EQUAL k, the winding
      flipped at every reflection (front_ccw = even number of reflections) and a
      world-space clip plane at the mirror that keeps only what lies behind it;
   d. shade the reflected draw: positions and normals of the *real* world point
      (interpolated from the untransformed vertices), lit by the real lights and the
      environment's image-based lighting (rasterizer.ibl, unoccluded), and seen
      from the virtual eye M'⁻¹·eye — the same as shading the reflected geometry with
      the reflected lights R·l from the real eye; add it, weighted by the product of
      the reflectances along the chain, into the reflected-radiance accumulation
      (Blend.ADD);
   e. recurse into the mirrors of the reflected world (level k + 1);
   f. restore: draw the mirror again with depth ALWAYS writing its depth and stencil
      EQUAL k → DECR, so siblings see their parent's depth and stencil again.
   A mirror whose plane faces away from the (virtual) eye, or is seen edge-on, draws
   nothing (logged as a skipped pass).
3. Merge: colour = Phong terms of the camera surface + mirror reflectance × reflected
   radiance on mirror pixels (reflect.shade_with_reflection).

Frame.reflected is the radiance arriving at the first-level mirror pixels from the
reflected world (unmultiplied by their reflectance; 0 elsewhere). No shadows are drawn
(shadow = 1): the path-traced reference has them, so compare over mirror pixels of a
scene whose reflected shadows are small, or accept that error.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .. import transforms
from ..compose import ReflectedWorld, Shadows, camera_shadows
from ..geometry import camera_rays
from ..interpolate import Fragments
from ..passes import CameraPass, Surface, close_frame, fragment_attributes, open_frame, shade_terms
from ..pipeline import blend, draw
from ..reflect import mirror_fragments, reflected_image, shade_with_reflection
from ..schema import Param, Technique, area_samples
from ..shading import combine
from ..state import Blend, Cull, DepthState, Func, PipelineState, StencilFace, StencilOp, StencilState
from ..texture_sampling import sample_equirect

_NO_COLOR = (False, False, False, False)
_ACCUMULATE = PipelineState(blend=Blend.ADD)


def planar_mirrors(scene) -> list[tuple[int, np.ndarray]]:
    """(object id, plane (4,) unit normal towards the reflecting side) of every planar
    mirror of the scene."""
    out = []
    for o_id, obj in enumerate(scene.objects):
        if scene.material_of(obj).is_mirror:
            plane = obj.mesh.plane()
            if plane is not None:
                out.append((o_id, plane))
    return out


class _Recursion:
    """One render's recursion state (local to the call): the framebuffer whose depth and
    stencil the levels share, the reflected-radiance accumulation in fb.color, and the
    levels reached (stencil values used)."""

    def __init__(self, c: CameraPass, shading: str, depth: int, shadows: Optional[Shadows] = None):
        self.c, self.shadows = c, shadows
        v, fb = c.view, c.fb
        self.v, self.fb, self.shading, self.depth, self.log = v, fb, shading, depth, c.log
        self.mirrors = planar_mirrors(v.scene)
        self.mirror_tris = {o: v.geo.object_triangles([o]) for o, _ in self.mirrors}
        self.rays = camera_rays(v.scene.camera).reshape(-1, 3)
        self.levels = np.zeros(fb.stencil.shape, np.uint8)  # deepest level reached per pixel
        self.draws = []  # (level, object id, drawn fragments) of every reflected-world draw

    def run(self):
        self._level(1, np.eye(4), None, np.ones((self.fb.height * self.fb.width, 3)), True)

    def _level(self, k: int, model: np.ndarray, parent_clip, weight: np.ndarray, first: bool):
        """The mirrors of the world drawn with `model` (world-from-real) inside stencil
        level k − 1; weight (H·W, 3) reflectance product of the chain so far, relative to
        the first mirror (whose reflectance the merge applies)."""
        v, fb, g = self.v, self.fb, self.v.geo
        eye = v.eye
        inv = np.linalg.inv(model)
        virtual_eye = (inv @ np.r_[eye, 1.0])[:3]
        front_ccw = bool(np.linalg.det(model[:3, :3]) > 0)  # each reflection flips the winding
        clip = () if parent_clip is None else (tuple(parent_clip),)
        for o_id, plane in self.mirrors:
            name = v.scene.objects[o_id].name
            side = float(plane[:3] @ virtual_eye + plane[3])
            if side <= 1e-9 * max(1.0, float(np.abs(virtual_eye).max())):
                self.log.skip("mirror", f"{name} at level {k}: its plane faces away from the "
                                        f"{'' if k == 1 else 'virtual '}eye (seen from behind or edge-on)")
                continue
            tris = self.mirror_tris[o_id]
            w = weight if first else weight * g.mirror[o_id]  # reflectances of levels 2..k
            # a. mark the mirror's visible pixels: stencil k − 1 → k.
            with self.log.run("stencil"):
                mark = PipelineState(
                    depth=DepthState(True, Func.LEQUAL, False),
                    stencil=StencilState.both(StencilFace(Func.EQUAL, k - 1, dppass=StencilOp.INCR)),
                    cull=Cull.BACK, front_ccw=front_ccw, color_mask=_NO_COLOR, clip_planes=clip)
                marked = draw(fb, g.positions, tris, v.view_proj, mark, model=model, work=self.log.work)
            if marked.fragments == 0:
                self.log.skip("mirror", f"{name} at level {k}: no visible pixel")
                continue
            region = fb.stencil.reshape(-1) == k
            # b. far depth where stencil == k.
            fb.depth.reshape(-1)[region] = 1.0
            # c. the reflected world, behind the mirror, only where stencil == k.
            refl = transforms.reflection(plane)
            child = model @ refl  # real → virtual world of this mirror, then the parent's
            drawn_plane = plane @ inv  # the mirror's plane in the drawn (parent) space
            keep_behind = -drawn_plane
            others = g.triangles[g.tri_object != o_id]
            with self.log.run("reflect"):
                state = PipelineState(
                    stencil=StencilState.both(StencilFace(Func.EQUAL, k)),
                    cull=Cull.NONE, front_ccw=not front_ccw, clip_planes=(tuple(keep_behind),))
                vis = draw(fb, g.positions, others, v.view_proj, state, model=child, work=self.log.work)
            self.draws.append((k, o_id, vis.fragments))
            self.levels.reshape(-1)[region] = k
            # d. shade from the virtual eye (shadowed by the provider, if any); accumulate
            #    weight × radiance.
            child_eye = (np.linalg.inv(child) @ np.r_[eye, 1.0])[:3]
            with self.log.run("reflect_shade"):
                world = self._reflected_surface(k, name, child, child_eye, vis, o_id)
                if self.shadows is None:
                    self._accumulate(vis, world.surface, None, w, region, child)
            if self.shadows is not None:
                shadow = self.shadows.reflected(self.c, world)
                with self.log.run("reflect_shade"):
                    self._accumulate(vis, world.surface, shadow, w, region, child)
            # e. mirrors seen in this mirror.
            if k < self.depth:
                self._level(k + 1, child, keep_behind, w, False)
            # f. restore the mirror's depth and the parent's stencil level.
            with self.log.run("stencil"):
                restore = PipelineState(
                    depth=DepthState(True, Func.ALWAYS, True),
                    stencil=StencilState.both(StencilFace(Func.EQUAL, k, dppass=StencilOp.DECR)),
                    cull=Cull.BACK, front_ccw=front_ccw, color_mask=_NO_COLOR, clip_planes=clip)
                draw(fb, g.positions, tris, v.view_proj, restore, model=model, work=self.log.work)


    def _reflected_surface(self, k: int, name: str, child: np.ndarray, child_eye: np.ndarray, vis,
                           o_id: int) -> ReflectedWorld:
        """The reflected draw's fragments at their real-world points, with their
        unshadowed terms towards the virtual eye `child_eye` (3,) (passes.shade_terms)."""
        v, g = self.v, self.v.geo
        frags = Fragments(vis)
        # the draw indexed the triangles of every object but the mirror: map back to g.triangles.
        tri_ids = np.flatnonzero(g.tri_object != o_id)
        frags.tri = tri_ids[frags.tri].astype(np.int32)
        pos, nrm, obj = fragment_attributes(v, frags, self.shading)
        terms = shade_terms(v, frags, pos, nrm, obj, self.shading, child_eye, self.log.work, clip=v.view_proj @ child)
        return ReflectedWorld(k, name, child, self.fb.depth, Surface(frags, pos, nrm, obj, *terms))

    def _accumulate(self, vis, s: Surface, shadow, w: np.ndarray, region: np.ndarray, child: np.ndarray):
        """fb.color += w × the reflected surface's radiance (ambient + emission + Σ shadow ·
        direct), and w × the environment where the reflected ray meets no surface."""
        v, fb = self.v, self.fb
        radiance = combine(s.ambient, s.direct, shadow, s.emission)
        blend(fb, vis, (w[s.frags.pixels] * radiance).astype(np.float32), _ACCUMULATE, pixels=s.frags.pixels)
        if v.scene.environment is not None:
            missed = region.copy()
            missed[s.frags.pixels] = False
            dirs = self.rays[missed] @ np.linalg.inv(child)[:3, :3].T  # drawn → real directions
            dirs /= transforms.row_norms(dirs, keepdims=True)
            env = sample_equirect(v.scene.environment.image, dirs)
            self.log.work.add(texture_taps=len(dirs))
            fb.color.reshape(-1, 4)[missed, :3] += (w[missed] * env).astype(np.float32)


def reflections(c: CameraPass, params: dict, shading: str, shadow: np.ndarray, shadows: Optional[Shadows] = None):
    """The reflection provider: the stencil-masked reflected worlds drawn into c.fb
    (whose depth and stencil they overwrite; colour accumulates the reflected radiance),
    then pass "merge". Returns (radiance (K, 3) float32, reflected (H, W, 3) float32 or
    None without planar mirrors, the _Recursion). shadow: (K, L) float32 factors of the
    camera fragments; shadows: the provider that shadows the reflected worlds too (None:
    they are drawn unshadowed)."""
    rec = _Recursion(c, shading, params["depth"], shadows)
    if not rec.mirrors:
        c.log.skip("mirror", "scene has no planar mirror")
    else:
        rec.run()
    with c.log.run("merge"):
        s = c.surface
        mask = mirror_fragments(c.view, s)
        arriving = s.frags.gather(c.fb.color, 3)  # (K, 3) float64 of the float32 accumulated colour
        radiance = shade_with_reflection(c.view, s, shadow, arriving, mask)
        reflected = reflected_image(s, arriving, mask) if rec.mirrors else None
    return radiance, reflected, rec


def _render(scene, params: dict, shading: str, memo=None, shadows: Optional[Shadows] = None):
    c = open_frame(scene, shading, params["area_samples"], memo, None if shadows is None else shadows.adapt)
    camera_depth = c.fb.depth.copy()
    shadow, depth = camera_shadows(c, shadows, "mirror draws no shadows (the reflected worlds are lit by every light)")
    radiance, reflected, rec = reflections(c, params, shading, shadow, shadows)
    return close_frame(c, TECHNIQUE.name, params, shading, shadow, radiance,
                       depth=camera_depth if depth is None else depth, reflected=reflected), rec


def render(scene, params: dict, shading: str, memo=None, shadows: Optional[Shadows] = None):
    return _render(scene, params, shading, memo, shadows)[0]


def render_levels(scene, params: dict | None = None, shading: str = "phong", shadows: Optional[Shadows] = None):
    """(Frame, levels (H, W) uint8 deepest stencil level reached per pixel, draws
    [(level, mirror object id, fragments)]) — for tests and reports."""
    frame, rec = _render(scene, TECHNIQUE.resolve(params), shading, shadows=shadows)
    return frame, rec.levels, rec.draws


TECHNIQUE = Technique("mirror", "planar mirrors: stencil-masked reflected worlds, recursive to `depth` "
                      "levels", render, {
    "depth": Param(2, "mirror recursion levels (mirrors seen in mirrors)", minimum=1, maximum=8),
    "area_samples": area_samples(),
}, reflection=render)
