"""Mitsuba 3 XML scenes as penumbra scenes: parsed by Mitsuba's own loader
(`mitsuba.load_file`, in the `scalar_rgb` variant, in a child process), then mapped
into the scene model.

What maps (anything else is an error naming the plugin, its id and the file, or —
with `approximate` — is left out or replaced, each substitution listed in
`Scene.purpose` and returned):

- sensor `perspective`: fov (any `fov_axis`: Mitsuba's x_fov is converted to the
  vertical fov), to_world (eye = to_world · 0, view = to_world's +z, up = its +y), near
  clip, the film's size; the far clip, at most 1.5 × the farthest vertex or light from
  the eye (the rasterizer's depth range).
- shapes: every mesh Mitsuba loads (obj, ply, serialized, cube, …) as its world-space
  triangles and vertex normals (computed when the file has none; an id
  `name.role-<role>` sets the object's role, as `penumbra export` writes it); `rectangle` as two
  triangles and `sphere` as an icosphere (subdivision 4), with their to_world; with an
  `area` emitter a rectangle is a rect light and a sphere a sphere light.
- BSDFs (inside `twosided` too — a planar two-sided surface is turned to face the
  camera, penumbra's BRDFs being one-sided; other meshes keep their winding): `diffuse` with an rgb or
  `bitmap` reflectance; `conductor` and
  `roughconductor` with α ≤ 0.05 as a mirror (reflectance: specular_reflectance × the
  normal-incidence Fresnel of its eta/k, 1 for material "none"); `plastic` and
  `roughplastic` as Blinn-Phong with albedo = diffuse_reflectance, specular =
  specular_reflectance × ((η − 1)/(η + 1))² (the coating's normal-incidence Fresnel
  reflectance) and exponent = 2/α² − 2 (plastic: α = 0.01).
- `bitmap` reflectances (diffuse, a plastic's diffuse_reflectance) as albedo textures:
  the linear pixels Mitsuba evaluates (8-bit files decoded by Mitsuba's own sRGB
  curve, read off a probe texture; `raw` 8-bit ones as k/255; float files as stored),
  filter bilinear or nearest and wrap repeat / clamp / mirror as the texture behaves
  (Mitsuba's Python API does not expose the two settings: they are told apart by
  evaluating the texture where they differ); the shapes' texture coordinates, with the
  texture's to_uv baked in, as Mesh.uvs with v flipped (penumbra's v = 1 − Mitsuba's:
  scenes.model.Texture); a rectangle's are Mitsuba's (0, 0) … (1, 1) over its corners.
  A textured shape without texture coordinates (a sphere, a mesh without them) is an
  error, or with `approximate` drawn with the texture's mean albedo; other textures
  (checkerboard, …) are errors.
- emitters: `point`, `spot`, `directional`, `area` on rectangles and spheres, `envmap`
  (its pixels) and `constant` (a uniform environment).
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
from pathlib import Path
from typing import Optional

import numpy as np

from . import shapes
from . import validation as v
from .model import (TEXTURE_WRAPS, Camera, DirectionalLight, Environment, Material, Mesh, Object, PointLight,
                    RectLight, Scene, SphereLight, SpotLight, Texture)
from .textures import texture_mean

#: Roughness up to which a rough conductor is taken as a perfect mirror.
MIRROR_ALPHA = 0.05
#: The α a smooth plastic is given (exponent 2/α² − 2 = 19998).
SMOOTH_PLASTIC_ALPHA = 0.01
#: A shape id `name.role-<role>` gives the object that role (what `penumbra export` writes).
ROLE_MARK = ".role-"
ROLES = ("occluder", "receiver", "both", "auto")

#: Icosphere subdivisions of an imported sphere (5120 triangles).
SPHERE_SUBDIVISIONS = 4
#: Mitsuba's texture coordinates of a rectangle's corners (−1, −1), (1, −1), (1, 1), (−1, 1).
RECTANGLE_UV = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
#: At most this many texel positions are compared when a bitmap's wrap mode and filter
#: are told apart (rows or columns are thinned out beyond it).
_PROBE_CANDIDATES = 1 << 19


class XmlError(ValueError):
    """Something in the XML scene penumbra cannot draw: `key` names the plugin
    ("shape 'id' (type)"), the message what is wrong."""

    def __init__(self, key: str, problem: str):
        super().__init__(problem)
        self.key, self.problem = key, problem


def load_xml(path, width: Optional[int] = None, height: Optional[int] = None,
             approximate: bool = False) -> tuple[Scene, list[str]]:
    """The Scene of a Mitsuba XML file and the substitutions made (approximate only).

    Mitsuba parses it in a child process: importing Mitsuba here would fix Dr.Jit's
    set-up (the libLLVM the ground truth's variant needs) before the harness chooses it."""
    import pickle
    import subprocess
    import sys

    request = pickle.dumps((str(path), width, height, approximate))
    done = subprocess.run([sys.executable, "-c", "from scenes.mitsuba_xml import _child; _child()"],
                          input=request, capture_output=True, check=False)
    try:
        kind, value = pickle.loads(done.stdout)
    except Exception:
        last = (done.stderr.decode(errors="replace").strip().splitlines() or ["no output"])[-1]
        raise XmlError("", f"the Mitsuba XML reader failed: {last}") from None
    if kind == "error":
        raise XmlError(*value)
    _read_only(value[0])
    return value


def _read_only(scene: Scene) -> None:
    """Make the scene's arrays read-only again, as the model's are (pickling drops the
    flag): meshes, transforms, texture and environment pixels."""
    arrays = [a for o in scene.objects for a in (o.transform, o.mesh.positions, o.mesh.triangles, o.mesh.normals,
                                                 o.mesh.uvs)]
    arrays += [m.texture.image for m in scene.materials.values() if m.texture is not None]
    arrays += [scene.environment.image] if scene.environment is not None else []
    for a in arrays:
        if isinstance(a, np.ndarray):
            a.setflags(write=False)


def _child() -> None:
    """The child process of load_xml: a pickled request on stdin, ("ok", (Scene, notes))
    or ("error", (key, problem)) pickled on stdout."""
    import pickle
    import sys

    path, width, height, approximate = pickle.loads(sys.stdin.buffer.read())
    try:
        result = ("ok", _load_here(path, width, height, approximate))
    except XmlError as exc:
        result = ("error", (exc.key, exc.problem))
    sys.stdout.buffer.write(pickle.dumps(result))


def _load_here(path, width, height, approximate) -> tuple[Scene, list[str]]:
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    try:
        loaded = mi.load_file(str(path), optimize=False)
    except Exception as exc:  # Mitsuba's parser errors are RuntimeErrors with its own text
        raise XmlError("", f"Mitsuba cannot load it: {' '.join(str(exc).split())}") from None
    return _Importer(mi, Path(path), approximate).scene(loaded, width, height)


def _describe(plugin, kind: str) -> str:
    ident = plugin.id() if hasattr(plugin, "id") else ""
    return f"{kind} '{ident}' ({plugin.class_name()})" if ident else f"{kind} ({plugin.class_name()})"


def _vec(value) -> tuple:
    return tuple(float(x) for x in np.ravel(np.asarray(value, np.float64)))


def _matrix(transform) -> np.ndarray:
    return np.array(transform.matrix, np.float64).reshape(4, 4)


def _rgb(params, key: str, what: str) -> tuple:
    if f"{key}.value" not in params:
        textured = [k for k in params.keys() if k.startswith(key + ".")]
        raise XmlError(what, f"{key}: only a constant rgb value is supported here"
                             + (f" (it is a texture: {', '.join(textured)})" if textured else ""))
    value = _vec(params[f"{key}.value"])
    return value * 3 if len(value) == 1 else value[:3]


def _has(p, key: str) -> bool:
    """Whether a BSDF's parameters `p` have `key` as a constant or a bitmap."""
    return f"{key}.value" in p or f"{key}.data" in p


def _wrap_index(k: np.ndarray, n: int, mode: str) -> np.ndarray:
    """The texel index Mitsuba's (Dr.Jit's) wrap mode reads for index k of n."""
    if mode == "repeat":
        return np.mod(k, n)
    if mode == "clamp":
        return np.clip(k, 0, n - 1)
    m = np.mod(k, 2 * n)  # mirror: 0 … n−1, then n−1 … 0
    return np.where(m < n, m, 2 * n - 1 - m)


def _thinned(n: int, most: int) -> np.ndarray:
    """0 … n−1, or `most` of them evenly spread."""
    return np.arange(n) if n <= most else np.unique(np.linspace(0, n - 1, max(1, most)).round().astype(np.int64))


class _Importer:
    def __init__(self, mi, path: Path, approximate: bool):
        self.mi, self.path, self.approximate = mi, path, approximate
        self.notes: list[str] = []
        self.materials: dict[str, Material] = {}
        self.to_uv: dict[str, np.ndarray] = {}  # textured material → its texture's to_uv (3 × 3)
        self._srgb: Optional[np.ndarray] = None

    def problem(self, key: str, text: str, substitute: str) -> None:
        """Not drawable as it is: an error, or with `approximate` a listed substitution."""
        if not self.approximate:
            raise XmlError(key, f"{text} (--approximate: {substitute})")
        self.notes.append(f"{key}: {text} → {substitute}")

    # -- the whole scene ---------------------------------------------------------------

    def scene(self, loaded, width, height) -> tuple[Scene, list[str]]:
        camera = self.camera(loaded, width, height)
        self.eye = camera.origin
        objects, lights = [], []
        for shape in loaded.shapes():
            found = self.shape(shape, len(objects))
            if isinstance(found, Object):
                objects.append(found)
            elif found is not None:
                lights.append(found)
        environment = None
        for emitter in loaded.emitters():
            if emitter.class_name() == "AreaLight":
                continue  # the shapes' own: handled with them
            found = self.emitter(emitter)
            if isinstance(found, Environment):
                environment = found
            elif found is not None:
                lights.append(found)
        if not objects:
            raise XmlError("", "no shape penumbra can draw")
        if not lights and environment is None:
            raise XmlError("", "no light penumbra can draw and no environment")
        camera = self.fit_far(camera, objects, lights)
        purpose = f"imported from {self.path.name} (Mitsuba XML)"
        if self.notes:
            purpose += "; approximated: " + "; ".join(self.notes)
        scene = Scene(name=self.path.stem, purpose=purpose, features=(), camera=camera, lights=tuple(lights),
                      materials=dict(self.materials), objects=tuple(objects), environment=environment,
                      path=str(self.path))
        from .features import infer_features

        return dataclasses.replace(scene, features=infer_features(scene)), list(self.notes)

    # -- sensor ------------------------------------------------------------------------

    def camera(self, loaded, width, height) -> Camera:
        sensors = loaded.sensors()
        if not sensors:
            raise XmlError("sensor", "the scene has no sensor")
        sensor = sensors[0]
        if sensor.class_name() != "PerspectiveCamera":
            raise XmlError(_describe(sensor, "sensor"), "only a perspective sensor is supported")
        p = self.mi.traverse(sensor)
        w, h = (int(x) for x in sensor.film().size())
        to_world = _matrix(p["to_world"])
        origin = to_world[:3, 3]
        forward = to_world[:3, 2] / np.linalg.norm(to_world[:3, 2])
        up = to_world[:3, 1] / np.linalg.norm(to_world[:3, 1])
        x_fov = math.radians(float(p["x_fov"]))
        fov_y = math.degrees(2.0 * math.atan(math.tan(x_fov / 2.0) * h / w))
        near, far = float(p["near_clip"]), float(p["far_clip"])
        return Camera(origin=_vec(origin), target=_vec(origin + forward), up=_vec(up), fov_y=fov_y,
                      near=near, far=far, width=int(width or w), height=int(height or h))

    @staticmethod
    def fit_far(camera: Camera, objects, lights) -> Camera:
        """The far plane pulled in to 1.5 × the farthest vertex or light from the eye:
        Mitsuba's default far clip (10⁴ with near 10⁻²) leaves a depth buffer no precision,
        and nothing lies beyond the geometry."""
        eye = np.asarray(camera.origin)
        points = [o.mesh.positions for o in objects] + [np.asarray([light.position]) for light in lights
                                                         if hasattr(light, "position")]
        reach = max(float(np.linalg.norm(p - eye, axis=1).max()) for p in points)
        far = min(camera.far, max(1.5 * reach, 2.0 * camera.near))
        return dataclasses.replace(camera, far=far)

    # -- shapes ------------------------------------------------------------------------

    def shape(self, shape, index: int):
        kind = shape.class_name()
        what = _describe(shape, "shape")
        p = self.mi.traverse(shape)
        emitter = shape.emitter()
        if emitter is not None:
            return self.shape_light(shape, kind, what, emitter)
        if kind == "Rectangle":
            corners = (_matrix(p["to_world"]) @ np.array([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1],
                                                          [-1, 1, 0, 1]], float).T).T[:, :3]
            normal = np.cross(corners[1] - corners[0], corners[3] - corners[0])
            normal = np.tile(normal / np.linalg.norm(normal), (4, 1))
            arrays = (corners, np.array([[0, 1, 2], [0, 2, 3]]), normal, RECTANGLE_UV)
        elif kind == "Sphere":
            arrays = None
        elif "vertex_positions" in p and "faces" in p:
            arrays = self.mesh_arrays(p)
        else:
            self.problem(what, "this shape type is not supported", "left out")
            return None
        name, role = shape.id() or f"shape{index}", "auto"
        if ROLE_MARK in name and name.rsplit(ROLE_MARK, 1)[1] in ROLES:
            name, role = name.rsplit(ROLE_MARK, 1)
        material = self.material(shape.bsdf(), what)
        if material is None:
            return None
        uvs = None
        if self.materials[material].texture is not None:
            if arrays is None or arrays[3] is None:
                self.problem(what, f"material '{material}' has a bitmap texture, but the shape has no texture "
                                   "coordinates" + (" (penumbra's sphere is an icosphere)" if arrays is None else ""),
                             "drawn with the texture's mean albedo")
                material = self.untextured(material)
            else:
                uvs = self.penumbra_uvs(material, arrays[3])
        if arrays is None:
            mesh = shapes.transform_mesh(shapes.icosphere(1.0, SPHERE_SUBDIVISIONS), _matrix(p["to_world"]))
        else:
            try:
                mesh = shapes.mesh_from_arrays(arrays[0], arrays[1], what, arrays[2], uvs)
            except v.Invalid as exc:
                raise XmlError(what, exc.problem) from None
        if shape.bsdf().class_name() == "TwoSidedBRDF":
            mesh = self.facing(mesh)
        return Object(name=name, shape="mesh", params={"file": f"{self.path.name}#{name}"},
                      transform=np.eye(4), material=material, mesh=mesh, role=role)

    def facing(self, mesh) -> Mesh:
        """A two-sided planar surface (a wall, a floor), one-sided as penumbra's BRDFs
        are: turned (winding and normals) to face the eye when it faces away — the side
        a room's walls are seen and lit from. Other meshes (closed objects, whose outside
        is the side that shows) stay as they are."""
        plane = mesh.plane()
        if plane is None:
            return mesh
        p = mesh.positions[mesh.triangles]
        normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        facing = np.einsum("ij,ij->i", normal, np.asarray(self.eye, np.float64) - p.mean(axis=1))
        if facing.sum() >= 0:
            return mesh
        return shapes.mesh_from_arrays(mesh.positions, mesh.triangles[:, ::-1], "flipped", -mesh.normals, mesh.uvs)

    @staticmethod
    def mesh_arrays(p):
        """(positions, triangles, normals or None, Mitsuba texture coordinates or None) of a mesh."""
        positions = np.asarray(p["vertex_positions"], np.float64).reshape(-1, 3)
        normals = np.asarray(p["vertex_normals"], np.float64).reshape(-1, 3) if "vertex_normals" in p else None
        uv = np.asarray(p["vertex_texcoords"], np.float64).reshape(-1, 2) if "vertex_texcoords" in p else None
        return (positions, np.asarray(p["faces"]).reshape(-1, 3),
                normals if normals is not None and normals.shape == positions.shape else None,
                uv if uv is not None and len(uv) == len(positions) else None)

    def penumbra_uvs(self, material: str, uv: np.ndarray) -> np.ndarray:
        """Penumbra's texture coordinates of a shape's Mitsuba ones under the material's
        texture: its to_uv applied, v flipped."""
        m = self.to_uv[material]
        t = np.asarray(uv, np.float64) @ m[:2, :2].T + m[:2, 2]
        return np.column_stack([t[:, 0], 1.0 - t[:, 1]])

    def untextured(self, material: str) -> str:
        """A material like `material` with its texture's mean albedo instead of the texture."""
        name = f"{material}.mean"
        self.materials.setdefault(name, dataclasses.replace(self.materials[material], name=name, texture=None))
        return name

    def shape_light(self, shape, kind: str, what: str, emitter):
        radiance = _rgb(self.mi.traverse(emitter), "radiance", what)
        p = self.mi.traverse(shape)
        m = _matrix(p["to_world"])
        name = shape.id() or kind.lower()
        if kind == "Rectangle":
            return RectLight(position=_vec(m[:3, 3]), u=_vec(2 * m[:3, 0]), v=_vec(2 * m[:3, 1]),
                             radiance=radiance, name=name)
        if kind == "Sphere":
            radius = float(np.linalg.norm(m[:3, 0]))
            return SphereLight(position=_vec(m[:3, 3]), radius=radius, radiance=radiance, name=name)
        self.problem(what, "an area emitter is supported on rectangles and spheres only", "left out")
        return None

    # -- materials ---------------------------------------------------------------------

    def material(self, bsdf, what: str) -> Optional[str]:
        """The material name for a shape's BSDF (added to the scene's materials). A
        `twosided` BSDF is read through its first BRDF's parameters (`brdf_0.…`), whose
        kind the parameter names tell (Mitsuba's Python API exposes no nested object)."""
        kind = bsdf.class_name()
        params = self.mi.traverse(bsdf)
        p = dict(params.items())
        prefix = ""
        if kind == "TwoSidedBRDF":
            prefix = "brdf_0."
            p = {k.removeprefix(prefix): val for k, val in p.items() if k.startswith(prefix)}
            kind = ("SmoothDiffuse" if _has(p, "reflectance") else
                    "SmoothConductor" if "eta.value" in p and "k.value" in p else
                    "RoughPlastic" if _has(p, "diffuse_reflectance") else "TwoSidedBRDF")
        name = bsdf.id() or f"{kind.lower()}{len(self.materials)}"
        here = f"{what}: bsdf {kind}"
        if name in self.materials:  # a shared BSDF (<ref id=…/>): read once
            return name
        if kind == "SmoothDiffuse":
            albedo, texture = self.reflectance(params, p, prefix, "reflectance", here, name)
            mat = Material(name, albedo=albedo, texture=texture)
        elif kind in ("SmoothConductor", "RoughConductor"):
            alpha = float(p["alpha"]) if "alpha" in p else 0.0
            if alpha > MIRROR_ALPHA:
                self.problem(here, f"alpha {alpha:g} > {MIRROR_ALPHA}: not a mirror", "drawn as a perfect mirror")
            mat = Material(name, albedo=(0.0, 0.0, 0.0), mirror=self.conductor_reflectance(p, here))
        elif kind in ("SmoothPlastic", "RoughPlastic"):
            alpha = float(p["alpha"]) if "alpha" in p else SMOOTH_PLASTIC_ALPHA
            eta = float(p["eta"]) if "eta" in p else 1.49
            spec = _rgb(p, "specular_reflectance", here) if "specular_reflectance.value" in p else (1.0, 1.0, 1.0)
            f0 = ((eta - 1.0) / (eta + 1.0)) ** 2  # the coating's normal-incidence Fresnel reflectance
            albedo, texture = self.reflectance(params, p, prefix, "diffuse_reflectance", here, name)
            mat = Material(name, albedo=albedo, texture=texture,
                           specular=tuple(float(c * f0) for c in spec), exponent=max(1.0, 2.0 / (alpha * alpha) - 2.0))
        else:
            self.problem(here, "this BSDF is not supported", "drawn as grey diffuse (albedo 0.5)")
            mat = Material(name, albedo=(0.5, 0.5, 0.5))
        self.materials.setdefault(name, mat)
        return name

    def reflectance(self, params, p, prefix: str, key: str, what: str, material: str):
        """(albedo, Texture or None) of a BSDF's reflectance `key`: an rgb value, or a
        bitmap texture (its mean the albedo; its to_uv kept for the shapes' coordinates)."""
        if f"{key}.data" in p:
            node = params.properties[f"{prefix}{key}.data"][2]  # (value, type, node, flags): the texture
            if node.class_name().startswith("BitmapTexture"):
                texture, to_uv = self.bitmap(node, f"{what}: {key}")
                self.to_uv[material] = to_uv
                return texture_mean(texture), texture
        if f"{key}.value" not in p:
            textured = [k for k in p if k.startswith(key + ".")]
            raise XmlError(what, f"{key}: only a constant rgb value or a bitmap texture is supported here"
                                 + (f" (it is another texture: {', '.join(textured)})" if textured else ""))
        return _rgb(p, key, what), None

    # -- bitmap textures ---------------------------------------------------------------

    def bitmap(self, node, what: str) -> tuple[Texture, np.ndarray]:
        """A Mitsuba bitmap texture as a Texture (its pixels as Mitsuba evaluates them,
        its filter and wrap mode as it behaves) and its to_uv (3 × 3)."""
        tp = self.mi.traverse(node)
        data = np.asarray(tp["data"])
        to_uv = np.array(tp["to_uv"].matrix, np.float64).reshape(3, 3)
        found = re.search(r"\braw = (\d)", str(node))
        raw = bool(found and int(found.group(1)))
        if data.dtype == np.uint8:  # 8-bit files stay 8-bit: Mitsuba decodes each texel it reads
            image = data.astype(np.float32) * np.float32(1.0 / 255.0) if raw else self.srgb_table()[data]
        else:
            image = data.astype(np.float32)
        if image.ndim != 3 or image.shape[2] not in (1, 3):
            raise XmlError(what, f"a bitmap of shape {image.shape} is not an RGB or grey picture")
        if image.shape[2] == 1:
            image = np.repeat(image, 3, axis=2)
        if not np.isfinite(image).all():
            raise XmlError(what, "the bitmap has non-finite values")
        if image.min() < 0 or image.max() > 1:
            self.problem(what, f"the bitmap's values reach [{float(image.min()):g}, {float(image.max()):g}]: an "
                               "albedo is in [0, 1]", "clipped to [0, 1]")
            image = np.clip(image, 0.0, 1.0)
        inverse = np.linalg.inv(to_uv)
        self.check_pixels(node, image, inverse, what)
        wrap = self.probe_wrap(node, image, inverse, what)
        filt = self.probe_filter(node, image, inverse, wrap, what)
        image = np.ascontiguousarray(image, np.float32)
        image.setflags(write=False)
        found = re.search(r'\bname = "([^"]*)"', str(node))
        file = found.group(1) if found else ""
        return (Texture(kind="file", image=image, filter=filt, wrap=wrap, params={"file": file} if file else {},
                        path=self.texture_path(file)), to_uv)

    def srgb_table(self) -> np.ndarray:
        """(256,) float32: what Mitsuba's bitmap evaluates for each 8-bit sRGB code value
        (Dr.Jit's own float32 sRGB curve), read off a 16 × 16 probe texture."""
        if self._srgb is None:
            codes = np.repeat(np.arange(256, dtype=np.uint8).reshape(16, 16, 1), 3, axis=2)
            bitmap = self.mi.Bitmap(codes)
            bitmap.set_srgb_gamma(True)
            probe = self.mi.load_dict({"type": "bitmap", "bitmap": bitmap, "filter_type": "nearest"})
            centres = (np.stack(np.meshgrid(np.arange(16), np.arange(16), indexing="ij"), -1).reshape(-1, 2)[:, ::-1]
                       + 0.5) / 16.0
            self._srgb = self.evaluate(probe, np.eye(3), centres)[:, 0].astype(np.float32)
        return self._srgb

    def evaluate(self, node, inverse: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(K, 3) float64: the texture at texture-space points t (K, 2) (after to_uv:
        the shape coordinates are inverse · t)."""
        mi = self.mi
        out = np.empty((len(t), 3))
        for k, (x, y) in enumerate(np.asarray(t, np.float64)):
            uv = inverse @ np.array([x, y, 1.0])
            si = mi.SurfaceInteraction3f()
            si.uv = mi.Point2f(float(uv[0]), float(uv[1]))
            value = _vec(node.eval(si))
            out[k] = value * 3 if len(value) == 1 else value[:3]
        return out

    @staticmethod
    def tolerance(image: np.ndarray) -> float:
        """How far Mitsuba's value at a probe may be from the predicted one: float32
        texture coordinates place a texel centre to about 2⁻²⁴ × the resolution (and
        the probes go up to twice beyond it), which a bilinear filter mixes in."""
        return 1e-3 + 2.0 ** -20 * max(image.shape[:2])

    def check_pixels(self, node, image: np.ndarray, inverse: np.ndarray, what: str) -> None:
        """The pixels read are the ones Mitsuba evaluates: at the centres of the darkest
        and brightest texel of the top-left 16 × 16 (any filter returns the texel there)."""
        corner = image[:16, :16].sum(axis=2)
        texels = [np.unravel_index(int(f(corner)), corner.shape) for f in (np.argmin, np.argmax)]
        h, w = image.shape[:2]
        t = np.array([[(j + 0.5) / w, (i + 0.5) / h] for i, j in texels])
        got = self.evaluate(node, inverse, t)
        if np.abs(got - np.array([image[i, j] for i, j in texels])).max() > self.tolerance(image):
            raise XmlError(what, "cannot read the bitmap's pixels as Mitsuba evaluates them")

    def probe_wrap(self, node, image: np.ndarray, inverse: np.ndarray, what: str) -> str:
        """The wrap mode the texture behaves by: at texel centres outside the picture,
        where the modes read different texels (the most different for each pair of
        modes), the one whose texels Mitsuba returns."""
        h, w = image.shape[:2]
        rows, cols = _thinned(h, _PROBE_CANDIDATES // (4 * w)), _thinned(w, _PROBE_CANDIDATES // (4 * h))
        outside_cols, outside_rows = np.r_[-w:0, w:2 * w], np.r_[-h:0, h:2 * h]
        i = np.concatenate([np.repeat(rows, len(outside_cols)), np.repeat(outside_rows, len(cols))])
        j = np.concatenate([np.tile(outside_cols, len(rows)), np.tile(cols, len(outside_rows))])
        predicted = {m: image[_wrap_index(i, h, m), _wrap_index(j, w, m)] for m in TEXTURE_WRAPS}
        return self.tell_apart(node, inverse, predicted, np.column_stack([(j + 0.5) / w, (i + 0.5) / h]),
                               TEXTURE_WRAPS, what, "wrap mode", self.tolerance(image))

    def probe_filter(self, node, image: np.ndarray, inverse: np.ndarray, wrap: str, what: str) -> str:
        """The filter the texture behaves by: a quarter texel from a texel's centre (the
        texel where they differ most), nearest returns the texel, bilinear mixes in its
        neighbours (3:1 in each direction)."""
        h, w = image.shape[:2]
        i = np.repeat(_thinned(h, _PROBE_CANDIDATES // w), w)
        j = np.tile(np.arange(w), len(i) // w)
        i1, j1 = _wrap_index(i + 1, h, wrap), _wrap_index(j + 1, w, wrap)
        bilinear = (0.5625 * image[i, j] + 0.1875 * image[i, j1] + 0.1875 * image[i1, j]
                    + 0.0625 * image[i1, j1])
        predicted = {"bilinear": bilinear, "nearest": image[i, j]}
        return self.tell_apart(node, inverse, predicted, np.column_stack([(j + 0.75) / w, (i + 0.75) / h]),
                               ("bilinear", "nearest"), what, "filter", self.tolerance(image))

    def tell_apart(self, node, inverse, predicted: dict, t: np.ndarray, names, what: str, setting: str,
                   tolerance: float) -> str:
        """Of the settings `names` (the first: Mitsuba's default), the one whose predicted
        values (K, 3) at texture-space points t (K, 2) Mitsuba's evaluation matches (to
        `tolerance`), probed where each pair of them differs most; the default where none
        differ (they are then the same texture)."""
        probes = []
        for a, b in [(a, b) for n, a in enumerate(names) for b in names[n + 1:]]:
            gap = np.abs(predicted[a] - predicted[b]).max(axis=1)
            k = int(np.argmax(gap))
            if gap[k] > 1e-6:
                probes.append(k)
        if not probes:
            return names[0]
        got = self.evaluate(node, inverse, t[probes])
        error = [float(np.abs(got - predicted[name][probes]).max()) for name in names]
        best = int(np.argmin(error))
        if error[best] > tolerance:
            self.problem(what, f"cannot tell the bitmap's {setting} (no {'/'.join(names)} matches its values)",
                         f"taken as {names[best]}")
        return names[best]

    def texture_path(self, file: str) -> Optional[str]:
        """The file a bitmap was read from: a `filename` in the XML with that base name,
        relative to the XML's folder (None when none is found)."""
        if not file:
            return None
        import xml.etree.ElementTree as ET

        try:
            for el in ET.parse(self.path).iter("string"):
                value = el.get("value") or ""
                if el.get("name") == "filename" and os.path.basename(value) == file:
                    candidate = self.path.parent / value
                    if candidate.is_file():
                        return str(candidate)
        except (OSError, ET.ParseError):
            pass
        return None

    def conductor_reflectance(self, p, what: str) -> tuple:
        """specular_reflectance × the normal-incidence Fresnel reflectance |(η−1+ik)/(η+1+ik)|²."""
        spec = _rgb(p, "specular_reflectance", what) if "specular_reflectance.value" in p else (1.0, 1.0, 1.0)
        if "eta.value" not in p:
            return spec
        eta, k = np.array(_rgb(p, "eta", what)), np.array(_rgb(p, "k", what))
        fresnel = ((eta - 1) ** 2 + k ** 2) / ((eta + 1) ** 2 + k ** 2)
        return tuple(float(s * f) for s, f in zip(spec, fresnel))

    # -- emitters ----------------------------------------------------------------------

    def emitter(self, emitter):
        kind = emitter.class_name()
        what = _describe(emitter, "emitter")
        p = self.mi.traverse(emitter)
        name = emitter.id() or kind.lower()
        if kind == "PointLight":
            return PointLight(position=_vec(p["position"]), intensity=_rgb(p, "intensity", what), name=name)
        if kind == "SpotLight":
            m = _matrix(p["to_world"])
            return SpotLight(position=_vec(m[:3, 3]), direction=_vec(m[:3, 2] / np.linalg.norm(m[:3, 2])),
                             intensity=_rgb(p, "intensity", what), cutoff_angle=float(p["cutoff_angle"]),
                             beam_width=float(p["beam_width"]), name=name)
        if kind == "DirectionalEmitter":
            m = _matrix(p["to_world"])
            return DirectionalLight(direction=_vec(m[:3, 2] / np.linalg.norm(m[:3, 2])),
                                    irradiance=_rgb(p, "irradiance", what), name=name)
        if kind == "EnvironmentMapEmitter":
            data = np.asarray(p["data"], np.float32)  # (H, W + 2, C): one wrapped column on each side
            image = np.ascontiguousarray(data[:, 1:-1, :3] * np.float32(p["scale"] if "scale" in p else 1.0))
            if not np.allclose(_matrix(p["to_world"]), np.eye(4)):
                self.problem(what, "a rotated environment map is not supported", "drawn unrotated")
            image.setflags(write=False)
            return Environment(kind="file", image=image, params={"scale": 1.0}, path=str(self.path))
        if kind == "ConstantBackgroundEmitter":
            image = np.ones((8, 16, 3), np.float32) * np.asarray(_rgb(p, "radiance", what), np.float32)
            image.setflags(write=False)
            return Environment(kind="file", image=image, params={"scale": 1.0}, path=str(self.path))
        self.problem(what, "this emitter is not supported", "left out")
        return None
