"""A `scenes.Scene` as a Mitsuba 3 scene: the very same triangles, camera, lights,
materials and environment pixels as the rasterizer draws.

Conventions (docs/conventions.md): meshes are built from the scene's own world-space arrays;
the camera is a perspective sensor with a vertical field of view and a box filter
(each sample lands in its own pixel); point → `point`, spot → `spot` (to_world's +z
is the spot axis), directional → `directional`, rect → a `rectangle` with an `area`
emitter (to_world maps [−1, 1]² to p ± u/2 ± v/2 and +z to the emitting side), sphere
→ a `sphere` with an `area` emitter; diffuse → `diffuse`; Blinn-Phong → the Python BSDF
`penumbra_blinn_phong` below (exactly the rasterizer's lobe); mirror → a perfect
`conductor` scaled by the mirror reflectance; environment → `envmap` from an EXR of
the scene's own equirect pixels.

Albedo textures: the reflectance (Blinn-Phong's albedo) is a `bitmap` texture of the
material's very float32 pixels (`raw`: no second sRGB decode), filter_type `bilinear`
for penumbra's trilinear and bilinear (the reference reconstructs the texture at its
sample points; mip-mapping is the rasterizer's antialiasing) and `nearest` for
nearest, the same wrap_mode; the objects using it get vertex texture coordinates
(u, 1 − v): Mitsuba's bitmap has v = 0 at the picture's top row, penumbra's at the
bottom (scenes.model.Texture). Objects without a texture get no texture coordinates.

Shape ids: objects are `obj<i>` and area-light emitters `light<i>`, so oracles map
Mitsuba's hits back to the rasterizer's object ids (lights: len(objects) + i).
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from scenes.files import write_exr
from scenes.model import (DirectionalLight, Material, PointLight, RectLight, Scene, SphereLight, SpotLight,
                          Texture)

BSDF_NAME = "penumbra_blinn_phong"

#: Mitsuba's bitmap filter_type for each penumbra texture filter.
MITSUBA_FILTER = {"trilinear": "bilinear", "bilinear": "bilinear", "nearest": "nearest"}


def integrator_depth(scene: Scene, mirror_recursion: int = 1) -> int:
    """Path depth the scene needs: direct light only 2; planar mirrors: recursion + 2;
    env-mapped (curved reflective) objects: 3 (Mitsuba counts the camera segment)."""
    planar = curved = False
    for obj in scene.objects:
        if scene.material_of(obj).is_mirror:
            if obj.mesh.plane() is not None:
                planar = True
            else:
                curved = True
    depth = 2
    if curved:
        depth = max(depth, 3)
    if planar:
        depth = max(depth, mirror_recursion + 2)
    return depth


def register_bsdf(mi) -> None:
    """Register the normalized Blinn-Phong BSDF with Mitsuba (idempotent per variant).

    f(wi, wo) = albedo/π + specular·(e + 8)/(8π)·max(0, n·h)^e, both directions above the
    surface (one-sided, like Mitsuba's own BSDFs). Sampling: a mixture of cosine-weighted
    hemisphere sampling and the Blinn lobe's half-vector density (e + 1)/(2π)·cos^e θh,
    chosen by the lobes' luminance weights; eval/pdf are exact, so estimates are unbiased.
    "albedo" is an RGB triple or a texture (evaluated at the hit; the mixture weight then
    uses its mean)."""
    import drjit as dr

    class BlinnPhong(mi.BSDF):
        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            albedo = props["albedo"]
            if isinstance(albedo, mi.Texture):
                self.texture = albedo
                kd = float(np.ravel(np.asarray(albedo.mean(), np.float64))[0])
            else:
                self.texture = None
                self.albedo = mi.Color3f(albedo)
                kd = float(np.mean(albedo))
            self.specular = mi.Color3f(props["specular"])
            self.exponent = mi.Float(props["exponent"])
            ks = float(np.mean(props["specular"]))
            self.p_spec = mi.Float(ks / (kd + ks) if kd + ks > 0 else 0.0)
            flags = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection
                     | mi.BSDFFlags.FrontSide)
            self.m_components = [flags]
            self.m_flags = flags

        def _albedo(self, si, active):
            return self.albedo if self.texture is None else self.texture.eval(si, active)

        def _value(self, wi, wo, albedo):
            h = dr.normalize(wi + wo)
            cos_h = dr.maximum(mi.Frame3f.cos_theta(h), 0.0)
            lobe = (self.exponent + 8.0) / (8.0 * dr.pi) * dr.power(cos_h, self.exponent)
            return albedo * dr.inv_pi + self.specular * lobe

        def _pdf(self, wi, wo):
            h = dr.normalize(wi + wo)
            cos_h = dr.maximum(mi.Frame3f.cos_theta(h), 0.0)
            pdf_h = (self.exponent + 1.0) * dr.inv_two_pi * dr.power(cos_h, self.exponent)
            pdf_spec = pdf_h / (4.0 * dr.maximum(dr.abs(dr.dot(wo, h)), 1e-8))
            pdf_diff = mi.warp.square_to_cosine_hemisphere_pdf(wo)
            return self.p_spec * pdf_spec + (1.0 - self.p_spec) * pdf_diff

        def _above(self, wi, wo):
            return (mi.Frame3f.cos_theta(wi) > 0.0) & (mi.Frame3f.cos_theta(wo) > 0.0)

        def eval(self, ctx, si, wo, active=True):
            ok = active & self._above(si.wi, wo)
            value = self._value(si.wi, wo, self._albedo(si, ok)) * mi.Frame3f.cos_theta(wo)
            return dr.select(ok, value, 0.0)

        def pdf(self, ctx, si, wo, active=True):
            ok = active & self._above(si.wi, wo)
            return dr.select(ok, self._pdf(si.wi, wo), 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            wi = si.wi
            # Specular: sample the half vector around the normal, reflect wi.
            cos_h = dr.power(1.0 - sample2.x, 1.0 / (self.exponent + 1.0))
            sin_h = dr.safe_sqrt(1.0 - cos_h * cos_h)
            phi = dr.two_pi * sample2.y
            h = mi.Vector3f(sin_h * dr.cos(phi), sin_h * dr.sin(phi), cos_h)
            wo_spec = 2.0 * dr.dot(wi, h) * h - wi
            wo_diff = mi.warp.square_to_cosine_hemisphere(sample2)
            use_spec = sample1 < self.p_spec
            wo = dr.select(use_spec, wo_spec, wo_diff)
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = wo
            bs.pdf = self._pdf(wi, wo)
            bs.eta = 1.0
            bs.sampled_type = dr.select(use_spec, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                        mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
            bs.sampled_component = mi.UInt32(0)
            ok = active & self._above(wi, wo) & (bs.pdf > 0.0)
            value = self._value(wi, wo, self._albedo(si, ok))
            weight = value * mi.Frame3f.cos_theta(wo) / dr.maximum(bs.pdf, 1e-12)
            return bs, dr.select(ok, weight, 0.0)

        def traverse(self, callback):
            pass

        def to_string(self):
            return f"BlinnPhong[exponent={self.exponent}]"

    mi.register_bsdf(BSDF_NAME, lambda props: BlinnPhong(props))


def _rgb(value) -> dict:
    return {"type": "rgb", "value": [float(c) for c in value]}


def texture_settings(texture: Texture) -> dict:
    """The bitmap plugin's settings for a texture (besides its pixels): raw (the pixels
    are linear already), filter_type (MITSUBA_FILTER), wrap_mode (the same names) and
    accel off (CUDA's hardware filtering interpolates with 8-bit fixed-point weights:
    the reference filters in float32 on every variant)."""
    return {"raw": True, "filter_type": MITSUBA_FILTER[texture.filter], "wrap_mode": texture.wrap, "accel": False}


def texture_dict(mi, texture: Texture) -> dict:
    """Mitsuba `bitmap` texture of a scene texture: its very float32 pixels (row 0 the
    top, as mi.Bitmap takes them)."""
    image = np.array(texture.image, np.float32, order="C")  # a writable copy: mi.Bitmap refuses read-only arrays
    return {"type": "bitmap", "bitmap": mi.Bitmap(image), **texture_settings(texture)}


def mitsuba_texcoords(uvs) -> np.ndarray:
    """(N, 2) float32 Mitsuba texture coordinates (u, 1 − v) of penumbra's (u, v)."""
    uvs = np.asarray(uvs, np.float64)
    return np.ascontiguousarray(np.column_stack([uvs[:, 0], 1.0 - uvs[:, 1]]), np.float32)


def bsdf_dict(material: Material, texture: dict | None = None) -> dict:
    """Mitsuba BSDF for a scene material (register_bsdf must have run). A textured
    material's reflectance (Blinn-Phong's albedo) is `texture`, the Mitsuba texture of
    material.texture (texture_dict, or a file-based bitmap for an XML file)."""
    if material.is_mirror:
        if max(material.albedo) > 0 or max(material.specular) > 0:
            raise ValueError(f"material '{material.name}': a mirror with diffuse or specular "
                             "terms has no Mitsuba counterpart here")
        return {"type": "conductor", "material": "none", "specular_reflectance": _rgb(material.mirror)}
    if material.texture is not None and texture is None:
        raise ValueError(f"material '{material.name}': a textured material needs its Mitsuba texture")
    if max(material.specular) > 0:
        albedo = [float(c) for c in material.albedo] if material.texture is None else texture
        return {"type": BSDF_NAME, "albedo": albedo,
                "specular": [float(c) for c in material.specular], "exponent": float(material.exponent)}
    return {"type": "diffuse", "reflectance": _rgb(material.albedo) if material.texture is None else texture}


def _mesh(mi, name: str, positions, triangles, normals, bsdf, uvs=None):
    """A Mitsuba mesh from world-space arrays (float32 on Mitsuba's side); `bsdf` a dict
    or a loaded BSDF; uvs (N, 2) penumbra texture coordinates, or None for a mesh without
    (mitsuba_texcoords)."""
    props = mi.Properties()
    props["bsdf"] = bsdf if isinstance(bsdf, mi.BSDF) else mi.load_dict(bsdf)
    mesh = mi.Mesh(name, len(positions), len(triangles), props=props, has_vertex_normals=True,
                   has_vertex_texcoords=uvs is not None)
    params = mi.traverse(mesh)
    buffers = [("vertex_positions", positions, np.float32), ("faces", triangles, np.uint32),
               ("vertex_normals", normals, np.float32)]
    if uvs is not None:
        buffers.append(("vertex_texcoords", mitsuba_texcoords(uvs), np.float32))
    # The buffers' own types: JIT arrays in llvm/cuda variants, dynamic arrays in scalar ones.
    for key, values, dtype in buffers:
        params[key] = type(params[key])(np.ascontiguousarray(values, dtype).ravel())
    params.update()
    return mesh


def _frame_matrix(mi, columns, origin):
    m = np.eye(4)
    for k, c in enumerate(columns):
        m[:3, k] = c
    m[:3, 3] = origin
    return mi.ScalarTransform4f(m.tolist())


def _perpendicular(d: np.ndarray) -> np.ndarray:
    a = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    return np.cross(d, a)


def light_dict(mi, light) -> dict:
    """Mitsuba emitter (or emitting shape) of a scene light."""
    if isinstance(light, PointLight):
        return {"type": "point", "position": list(map(float, light.position)), "intensity": _rgb(light.intensity)}
    if isinstance(light, SpotLight):
        p = np.asarray(light.position, float)
        d = np.asarray(light.direction, float)
        to_world = mi.ScalarTransform4f().look_at(origin=p.tolist(), target=(p + d).tolist(),
                                                  up=_perpendicular(d).tolist())
        return {"type": "spot", "to_world": to_world, "intensity": _rgb(light.intensity),
                "cutoff_angle": float(light.cutoff_angle), "beam_width": float(light.beam_width)}
    if isinstance(light, DirectionalLight):
        return {"type": "directional", "direction": list(map(float, light.direction)),
                "irradiance": _rgb(light.irradiance)}
    if isinstance(light, RectLight):
        u, v = np.asarray(light.u, float), np.asarray(light.v, float)
        return {"type": "rectangle", "to_world": _frame_matrix(mi, (u / 2, v / 2, light.normal), light.position),
                "emitter": {"type": "area", "radiance": _rgb(light.radiance)},
                "bsdf": {"type": "diffuse", "reflectance": _rgb((0, 0, 0))}}
    if isinstance(light, SphereLight):
        return {"type": "sphere", "center": list(map(float, light.position)), "radius": float(light.radius),
                "emitter": {"type": "area", "radiance": _rgb(light.radiance)},
                "bsdf": {"type": "diffuse", "reflectance": _rgb((0, 0, 0))}}
    raise TypeError(f"unknown light type {type(light).__name__}")


def envmap_file(scene: Scene, folder: Path) -> Path:
    """Write the scene's environment pixels to a content-addressed EXR in `folder`."""
    img = np.ascontiguousarray(scene.environment.image, np.float32)
    digest = hashlib.sha256(img.tobytes() + str(img.shape).encode()).hexdigest()[:24]
    path = Path(folder) / f"env-{digest}.exr"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        # write_exr writes atomically: a killed or concurrent writer must never leave a
        # partial file at `path`, which every later render would trust (tests/stress/test_faults.py).
        write_exr(path, img)
    return path


def sensor_dict(mi, scene: Scene, spp: int = 1, seed: int = 0) -> dict:
    cam = scene.camera
    to_world = mi.ScalarTransform4f().look_at(origin=list(map(float, cam.origin)),
                                              target=list(map(float, cam.target)), up=list(map(float, cam.up)))
    return {
        "type": "perspective", "fov": float(cam.fov_y), "fov_axis": "y", "to_world": to_world,
        "near_clip": float(cam.near), "far_clip": float(cam.far),
        "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(seed)},
        "film": {"type": "hdrfilm", "width": int(cam.width), "height": int(cam.height),
                 "rfilter": {"type": "box"}, "pixel_format": "rgb", "component_format": "float32"},
    }


def to_mitsuba(mi, scene: Scene, work_dir: Path, max_depth: int | None = None, spp: int = 1, seed: int = 0):
    """Load the scene into Mitsuba. work_dir holds the environment EXR.
    Returns the mi.Scene; shapes are named obj<i> / light<i>."""
    register_bsdf(mi)
    d = {"type": "scene",
         "integrator": {"type": "path", "max_depth": int(max_depth or integrator_depth(scene)),
                        "hide_emitters": False},
         "sensor": sensor_dict(mi, scene, spp, seed)}
    textured: dict = {}  # material name → its loaded BSDF: one texture in memory however many objects use it
    for i, obj in enumerate(scene.objects):
        m = obj.mesh
        material = scene.material_of(obj)
        if material.texture is None:
            d[f"obj{i}"] = _mesh(mi, f"obj{i}", m.positions, m.triangles, m.normals, bsdf_dict(material))
            continue
        if m.uvs is None:
            raise ValueError(f"object '{obj.name}': material '{material.name}' has a texture, "
                             "but the mesh has no texture coordinates")
        if material.name not in textured:
            textured[material.name] = mi.load_dict(bsdf_dict(material, texture_dict(mi, material.texture)))
        d[f"obj{i}"] = _mesh(mi, f"obj{i}", m.positions, m.triangles, m.normals, textured[material.name], m.uvs)
    for i, light in enumerate(scene.lights):
        d[f"light{i}"] = light_dict(mi, light)
    if scene.environment is not None:
        d["environment"] = {"type": "envmap", "filename": str(envmap_file(scene, work_dir)), "scale": 1.0}
    return mi.load_dict(d)


def shape_object_ids(mi, mi_scene, n_objects: int) -> np.ndarray:
    """(R,) int32 map from Mitsuba's shape registry ids (as reinterpret_array of a
    ShapePtr gives them; 0 = no hit) to the rasterizer's object ids (−1 for none)."""
    import drjit as dr

    reg = np.asarray(dr.reinterpret_array(mi.UInt32, mi_scene.shapes_dr()), np.int64)
    table = np.full(int(reg.max(initial=0)) + 1, -1, np.int32)
    for r, shape in zip(reg, mi_scene.shapes()):
        table[r] = object_id(shape.id(), n_objects)
    return table


def object_id(shape_name: str, n_objects: int) -> int:
    """The rasterizer's object id of a Mitsuba shape named by to_mitsuba (−1: unknown)."""
    if shape_name.startswith("obj"):
        return int(shape_name[3:])
    if shape_name.startswith("light"):
        return n_objects + int(shape_name[5:])
    return -1
