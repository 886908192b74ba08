"""`penumbra export SCENE OUT.xml`: a penumbra scene as a Mitsuba 3 XML scene, so that it
opens in Mitsuba itself (or Blender's Mitsuba add-on).

The scene description is the ground truth's own (harness.mitsuba_scene: the sensor,
lights and BSDF dicts `to_mitsuba` loads), serialized as XML with the standard library's
ElementTree. What differs, and why:

- meshes are PLY files beside the XML (`meshes/<object>.ply`: the scene's world-space
  positions, triangles and vertex normals, written by trimesh), shapes of type `ply`;
- the environment's pixels are an EXR beside it (`textures/environment.exr`);
- a textured material's pixels are an EXR beside it too (`textures/<k>_<material>.exr`,
  float32 linear, read with `raw` so that Mitsuba decodes nothing), a `bitmap` with the
  references' filter_type, wrap_mode and accel (harness.mitsuba_scene.texture_settings); the
  PLY files of the objects using it carry their texture coordinates as Mitsuba's
  (s, t) = (u, 1 − v): Mitsuba's PLY loader takes them as stored (its OBJ loader flips
  v), and its bitmap puts t = 0 at the picture's top row. A trilinear (mip-mapped)
  filter is written as bilinear, as the references draw it — listed as an
  approximation, since the rasterizer's filter does not survive the trip;
- penumbra's normalized Blinn-Phong lobe is a Python BSDF registered at run time, which
  stock Mitsuba lacks: it is written as `roughplastic` (Beckmann, α = √(2/(e + 2)), the
  usual Blinn–Beckmann correspondence; diffuse reflectance = albedo, specular
  reflectance = specular) — an approximation, listed in a comment at the top of the file
  and in the command's output;
- the integrator is Mitsuba's `path` at the depth penumbra's references use
  (mitsuba_scene.integrator_depth), hide_emitters off;
- shape ids are the objects' names, with a role other than "auto" appended as
  `name.role-<role>` (what penumbra's importer, scenes.mitsuba_xml, reads back).
Everything else — camera, lights, diffuse and mirror materials — is exactly what the
references render.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.files import atomic_write, write_exr
from scenes.mitsuba_xml import ROLE_MARK
from scenes.model import Scene

from .mitsuba_scene import (BSDF_NAME, bsdf_dict, integrator_depth, light_dict, mitsuba_texcoords, sensor_dict,
                            texture_settings)

#: Plugin types by the XML element they are written as.
_EMITTERS = {"point", "spot", "directional", "area", "envmap", "constant"}
_TEXTURES = {"bitmap", "checkerboard"}
_SHAPES = {"ply", "obj", "rectangle", "sphere", "cube", "disk", "cylinder", "serialized"}
_BY_KEY = {"sampler": "sampler", "film": "film", "rfilter": "rfilter", "integrator": "integrator",
           "sensor": "sensor", "bsdf": "bsdf", "emitter": "emitter"}
_POINTS = {"position", "center", "origin", "target"}
_VECTORS = {"direction", "up"}


@dataclass(frozen=True)
class LookAt:
    """A to_world written as Mitsuba's <lookat> (the camera's: readable and editable)."""
    origin: tuple
    target: tuple
    up: tuple


def _element(key: str, plugin: dict) -> str:
    kind = plugin["type"]
    if key in _BY_KEY:
        return _BY_KEY[key]
    if kind in _SHAPES:
        return "shape"
    if kind in _EMITTERS:
        return "emitter"
    if kind in _TEXTURES:
        return "texture"
    return "bsdf"


def _numbers(values) -> str:
    return ", ".join(repr(float(v)) for v in values)


def _property(parent: ET.Element, name: str, value) -> None:
    """One plugin property as its XML element (Mitsuba 3's scene format)."""
    if isinstance(value, dict) and value.get("type") == "rgb":
        ET.SubElement(parent, "rgb", name=name, value=_numbers(value["value"]))
    elif isinstance(value, dict):
        _plugin(parent, name, value)
    elif isinstance(value, bool):
        ET.SubElement(parent, "boolean", name=name, value="true" if value else "false")
    elif isinstance(value, int):
        ET.SubElement(parent, "integer", name=name, value=str(value))
    elif isinstance(value, float):
        ET.SubElement(parent, "float", name=name, value=repr(value))
    elif isinstance(value, str):
        ET.SubElement(parent, "string", name=name, value=value)
    elif isinstance(value, (list, tuple)) and len(value) == 3:
        tag = "point" if name in _POINTS else "vector" if name in _VECTORS else "rgb"
        ET.SubElement(parent, tag, name=name, value=_numbers(value))
    elif isinstance(value, LookAt):
        transform = ET.SubElement(parent, "transform", name=name)
        ET.SubElement(transform, "lookat", origin=_numbers(value.origin), target=_numbers(value.target),
                      up=_numbers(value.up))
    elif hasattr(value, "matrix"):  # a ScalarTransform4f
        transform = ET.SubElement(parent, "transform", name=name)
        ET.SubElement(transform, "matrix", value=" ".join(repr(float(x)) for x in np.array(value.matrix).ravel()))
    else:
        raise TypeError(f"export: no XML for {name} = {value!r}")


def _plugin(parent: ET.Element, key: str, plugin: dict) -> None:
    el = ET.SubElement(parent, _element(key, plugin), type=plugin["type"])
    if key not in _BY_KEY:
        el.set("id" if el.tag == "shape" or parent.tag == "scene" else "name", key)
    for name, value in plugin.items():
        if name != "type":
            _property(el, name, value)


def stock_bsdf(material, texture: dict | None = None) -> tuple[dict, str | None]:
    """A BSDF stock Mitsuba loads for the material, and the substitution made (None when
    it is the references' own). `texture`: the textured material's bitmap (texture_file)."""
    d = bsdf_dict(material, texture)
    if d["type"] != BSDF_NAME:
        return d, None
    alpha = math.sqrt(2.0 / (material.exponent + 2.0))
    diffuse = {"type": "rgb", "value": [float(c) for c in material.albedo]} if texture is None else texture
    return ({"type": "roughplastic", "distribution": "beckmann", "alpha": alpha,
             "diffuse_reflectance": diffuse,
             "specular_reflectance": {"type": "rgb", "value": [float(c) for c in material.specular]}},
            f"material '{material.name}': normalized Blinn-Phong (exponent {material.exponent:g}) as roughplastic "
            f"(Beckmann, alpha {alpha:.4g})")


def texture_file(material, folder: Path, index: int) -> tuple[dict, Path, str | None]:
    """Write a textured material's pixels as `textures/<index>_<name>.exr` under
    `folder`: (its bitmap plugin, the file relative to folder, the substitution made or None)."""
    texture = material.texture
    exr = Path("textures") / f"{index:02d}_{_safe(material.name)}.exr"
    (folder / exr.parent).mkdir(parents=True, exist_ok=True)
    write_exr(folder / exr, texture.image)
    note = None
    if texture.filter == "trilinear":
        note = (f"material '{material.name}': trilinear (mip-mapped) texture filter as bilinear "
                "(as the references filter it)")
    return {"type": "bitmap", "filename": str(exr), **texture_settings(texture)}, exr, note


def _write_ply(path: Path, mesh, uvs: bool = False) -> None:
    """The mesh as a binary PLY: positions, normals and, with `uvs`, its texture
    coordinates as Mitsuba's (s, t) (mitsuba_texcoords)."""
    import trimesh

    visual = trimesh.visual.TextureVisuals(uv=mitsuba_texcoords(mesh.uvs).astype(np.float64)) if uvs else None
    tm = trimesh.Trimesh(vertices=mesh.positions, faces=mesh.triangles, vertex_normals=mesh.normals, process=False,
                         visual=visual)
    data = trimesh.exchange.ply.export_ply(tm, encoding="binary", vertex_normal=True)
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))


def export_scene(scene: Scene, out: Path, spp: int = 64) -> dict:
    """Write `scene` as Mitsuba XML at `out` (PLY meshes and the environment EXR beside
    it; the XML last, atomically). Returns {"xml", "files", "substitutions"}."""
    import mitsuba as mi  # the sensor's and lights' transforms are Mitsuba's own

    out = Path(out)
    folder = out.parent
    files, notes = [], []
    root = ET.Element("scene", version="3.0.0")
    _plugin(root, "integrator", {"type": "path", "max_depth": int(integrator_depth(scene)), "hide_emitters": False})
    cam = scene.camera
    _plugin(root, "sensor", {**sensor_dict(mi, scene, spp), "to_world": LookAt(cam.origin, cam.target, cam.up)})
    textures: dict = {}  # material name → its bitmap plugin (one EXR per material)
    for i, obj in enumerate(scene.objects):
        material = scene.material_of(obj)
        if material.texture is not None and material.name not in textures:
            textures[material.name], exr, note = texture_file(material, folder, len(textures))
            files.append(str(exr))
            if note:
                notes.append(note)
        if material.texture is not None and obj.mesh.uvs is None:
            raise ValueError(f"object '{obj.name}': material '{material.name}' has a texture, but the mesh has no "
                             "texture coordinates")
        ply = Path("meshes") / f"{i:02d}_{_safe(obj.name)}.ply"
        (folder / ply.parent).mkdir(parents=True, exist_ok=True)
        _write_ply(folder / ply, obj.mesh, uvs=material.texture is not None)
        files.append(str(ply))
        bsdf, note = stock_bsdf(material, textures.get(material.name))
        if note:
            notes.append(note)
        _plugin(root, shape_id(obj.name, obj.role), {"type": "ply", "filename": str(ply), "face_normals": False,
                                                     "bsdf": bsdf})
    for i, light in enumerate(scene.lights):
        _plugin(root, light.name or f"light{i}", light_dict(mi, light))
    if scene.environment is not None:
        exr = Path("textures") / "environment.exr"
        (folder / exr.parent).mkdir(parents=True, exist_ok=True)
        write_exr(folder / exr, scene.environment.image)
        files.append(str(exr))
        _plugin(root, "environment", {"type": "envmap", "filename": str(exr), "scale": 1.0})
    header = [f"penumbra scene '{scene.name}': {scene.purpose}",
              "written by `penumbra export`; meshes in world space (PLY), units as penumbra's (docs/scenes.md)"]
    header += [f"approximated: {n}" for n in notes]
    for line in reversed(header):
        root.insert(0, ET.Comment(" " + line.replace("--", "-") + " "))
    ET.indent(root)
    text = '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    atomic_write(out, text)
    return {"xml": str(out), "files": files, "substitutions": notes}


def shape_id(name: str, role: str) -> str:
    """An object's shape id: its name, and its role when it is not "auto" as
    `name.role-<role>` (penumbra's own annotation, which scenes.mitsuba_xml reads back
    and Mitsuba takes as a plain id)."""
    return name if role == "auto" else f"{name}{ROLE_MARK}{role}"


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "object"
