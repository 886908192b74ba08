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
  camera, penumbra's BRDFs being one-sided; other meshes keep their winding): `diffuse` with an rgb reflectance; `conductor` and
  `roughconductor` with α ≤ 0.05 as a mirror (reflectance: specular_reflectance × the
  normal-incidence Fresnel of its eta/k, 1 for material "none"); `plastic` and
  `roughplastic` as Blinn-Phong with albedo = diffuse_reflectance, specular =
  specular_reflectance × ((η − 1)/(η + 1))² (the coating's normal-incidence Fresnel
  reflectance) and exponent = 2/α² − 2 (plastic: α = 0.01).
- emitters: `point`, `spot`, `directional`, `area` on rectangles and spheres, `envmap`
  (its pixels) and `constant` (a uniform environment).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Optional

import numpy as np

from . import shapes
from . import validation as v
from .model import (Camera, DirectionalLight, Environment, Material, Mesh, Object, PointLight, RectLight, Scene,
                    SphereLight, SpotLight)

#: Roughness up to which a rough conductor is taken as a perfect mirror.
MIRROR_ALPHA = 0.05
#: The α a smooth plastic is given (exponent 2/α² − 2 = 19998).
SMOOTH_PLASTIC_ALPHA = 0.01
#: A shape id `name.role-<role>` gives the object that role (what `penumbra export` writes).
ROLE_MARK = ".role-"
ROLES = ("occluder", "receiver", "both", "auto")

#: Icosphere subdivisions of an imported sphere (5120 triangles).
SPHERE_SUBDIVISIONS = 4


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
    return value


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


class _Importer:
    def __init__(self, mi, path: Path, approximate: bool):
        self.mi, self.path, self.approximate = mi, path, approximate
        self.notes: list[str] = []
        self.materials: dict[str, Material] = {}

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
            mesh = shapes.mesh_from_arrays(corners, np.array([[0, 1, 2], [0, 2, 3]]), what, normal)
        elif kind == "Sphere":
            unit = shapes.icosphere(1.0, SPHERE_SUBDIVISIONS)
            mesh = shapes.transform_mesh(unit, _matrix(p["to_world"]))
        elif "vertex_positions" in p and "faces" in p:
            mesh = self.mesh_arrays(p, what)
        else:
            self.problem(what, "this shape type is not supported", "left out")
            return None
        name, role = shape.id() or f"shape{index}", "auto"
        if ROLE_MARK in name and name.rsplit(ROLE_MARK, 1)[1] in ROLES:
            name, role = name.rsplit(ROLE_MARK, 1)
        material = self.material(shape.bsdf(), what)
        if material is None:
            return None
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
        return shapes.mesh_from_arrays(mesh.positions, mesh.triangles[:, ::-1], "flipped", -mesh.normals)

    def mesh_arrays(self, p, what: str):
        positions = np.asarray(p["vertex_positions"], np.float64).reshape(-1, 3)
        normals = np.asarray(p["vertex_normals"], np.float64).reshape(-1, 3) if "vertex_normals" in p else None
        try:
            return shapes.mesh_from_arrays(positions, np.asarray(p["faces"]).reshape(-1, 3), what,
                                           normals if normals is not None and normals.shape == positions.shape
                                           else None)
        except v.Invalid as exc:
            raise XmlError(what, exc.problem) from None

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
        p = dict(self.mi.traverse(bsdf).items())
        if kind == "TwoSidedBRDF":
            p = {k.removeprefix("brdf_0."): val for k, val in p.items() if k.startswith("brdf_0.")}
            kind = ("SmoothDiffuse" if "reflectance.value" in p else
                    "SmoothConductor" if "eta.value" in p and "k.value" in p else
                    "RoughPlastic" if "diffuse_reflectance.value" in p else "TwoSidedBRDF")
        name = bsdf.id() or f"{kind.lower()}{len(self.materials)}"
        here = f"{what}: bsdf {kind}"
        if kind == "SmoothDiffuse":
            mat = Material(name, albedo=_rgb(p, "reflectance", here))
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
            mat = Material(name, albedo=_rgb(p, "diffuse_reflectance", here),
                           specular=tuple(float(c * f0) for c in spec), exponent=max(1.0, 2.0 / (alpha * alpha) - 2.0))
        else:
            self.problem(here, "this BSDF is not supported", "drawn as grey diffuse (albedo 0.5)")
            mat = Material(name, albedo=(0.5, 0.5, 0.5))
        self.materials.setdefault(name, mat)
        return name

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
