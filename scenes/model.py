"""The renderer-neutral scene model: frozen data, no behaviour beyond derived values.

Conventions (docs/conventions.md): world is right-handed, +y up, metres; colours are linear
Rec.709 RGB triples; a point light's intensity is in W/sr, a directional light's
irradiance in W/m², area lights' radiance in W/(m² sr). Both renderers read these
objects and nothing else.

Arrays held by frozen dataclasses are never written after construction (they are
made read-only by the constructors in this package).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Optional, Union

import numpy as np

Vec3 = tuple[float, float, float]

#: The feature vocabulary (scenes.features.infer_features decides which a scene has).
FEATURES = (
    "planar_receiver",
    "nonplanar_receiver",
    "self_shadowing",
    "point_light",
    "spot_light",
    "directional_light",
    "area_light",
    "mirror",
    "reflective_curved",
    "environment",
    "eye_in_shadow",
    "false_shadow",
    "grazing_light",
    "albedo_texture",
)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera. `fov_y` is the vertical field of view in degrees.

    Image row 0 is the top; pixel (i, j) has its centre at (j + 0.5, i + 0.5).
    """

    origin: Vec3
    target: Vec3
    up: Vec3
    fov_y: float
    near: float
    far: float
    width: int
    height: int


@dataclass(frozen=True)
class PointLight:
    """Isotropic point light; irradiance at distance r is I·cosθ/r²."""

    position: Vec3
    intensity: Vec3  # W/sr, RGB
    name: str = ""


@dataclass(frozen=True)
class SpotLight:
    """Spot light with Mitsuba's falloff: full intensity inside `beam_width`,
    falling linearly *in angle* to zero at `cutoff_angle` (both half-angles, degrees)."""

    position: Vec3
    direction: Vec3  # unit vector, the direction the spot points
    intensity: Vec3  # W/sr on the axis, RGB
    cutoff_angle: float
    beam_width: float
    name: str = ""


@dataclass(frozen=True)
class DirectionalLight:
    """Distant light. `direction` is the unit direction the light travels."""

    direction: Vec3
    irradiance: Vec3  # W/m² on a surface facing the light, RGB
    name: str = ""


@dataclass(frozen=True)
class RectLight:
    """One-sided rectangular area light: centre `position`, full edge vectors `u`, `v`;
    it emits towards normalize(u × v) with uniform `radiance`."""

    position: Vec3
    u: Vec3
    v: Vec3
    radiance: Vec3  # W/(m² sr), RGB
    name: str = ""

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(np.asarray(self.u, float), np.asarray(self.v, float))
        return n / np.linalg.norm(n)

    @property
    def area(self) -> float:
        return float(np.linalg.norm(np.cross(np.asarray(self.u, float), np.asarray(self.v, float))))


@dataclass(frozen=True)
class SphereLight:
    """Spherical area light with uniform outgoing `radiance` over its surface."""

    position: Vec3
    radius: float
    radiance: Vec3  # W/(m² sr), RGB
    name: str = ""


Light = Union[PointLight, SpotLight, DirectionalLight, RectLight, SphereLight]


#: Texture filters (the rasterizer's minification filter; Texture's docstring).
TEXTURE_FILTERS = ("trilinear", "bilinear", "nearest")
#: Texture wrap modes (Mitsuba's bitmap `wrap_mode`).
TEXTURE_WRAPS = ("repeat", "clamp", "mirror")


@dataclass(frozen=True, eq=False)
class Texture:
    """A bitmap albedo texture.

    image: (H, W, 3) float32 linear Rec.709 RGB in [0, 1], row 0 the top of the picture
    (8-bit files are sRGB-decoded on loading, as Mitsuba decodes them).
    Texture coordinates follow OBJ / OpenGL: (u, v) = (0, 0) is the bottom-left corner
    of the picture and (1, 1) the top-right; texel (i, j) has its centre at
    u = (j + ½)/W, v = 1 − (i + ½)/H. (Mitsuba's bitmap puts v = 0 at the top: the
    conversion to Mitsuba writes 1 − v, as Mitsuba's own OBJ loader does.)
    filter: the rasterizer's filter — "trilinear" (a mip-mapped pyramid, OpenGL's
    LINEAR_MIPMAP_LINEAR), "bilinear" (LINEAR, level 0 only) or "nearest" (NEAREST).
    The reference reconstructs the texture with Mitsuba's bilinear filter (nearest for
    "nearest") at its sample points.
    wrap: "repeat", "clamp" (to the edge texels) or "mirror" (mirrored repeat).
    kind: "file" (path) or "checker"; params: the scene file's keys."""

    kind: str
    image: np.ndarray
    filter: str = "trilinear"
    wrap: str = "repeat"
    params: Mapping[str, object] = field(default_factory=dict)
    path: Optional[str] = None


@dataclass(frozen=True)
class Material:
    """Diffuse + normalized Blinn-Phong + mirror.

    BRDF (both renderers): f = albedo/π + specular·(exponent + 8)/(8π)·max(0, n·h)^exponent;
    a mirror reflects `mirror` times the radiance from the perfect reflection direction.
    texture: an albedo texture, which replaces `albedo` where the object has texture
    coordinates (`albedo` is then the texture's mean, for what needs one number).
    """

    name: str
    albedo: Vec3 = (0.8, 0.8, 0.8)
    specular: Vec3 = (0.0, 0.0, 0.0)
    exponent: float = 1.0
    mirror: Vec3 = (0.0, 0.0, 0.0)
    texture: Optional[Texture] = None

    @property
    def is_mirror(self) -> bool:
        return max(self.mirror) > 0.0


#: Mesh.plane's default tolerance (relative to the mesh's size).
PLANE_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh.

    positions: (N, 3) float64, in the space stated by the owner (world for Object.mesh).
    triangles: (M, 3) int32, counter-clockwise seen from the front (outside).
    normals:   (N, 3) float64 unit per-vertex (smooth) normals.
    uvs:       (N, 2) float64 per-vertex texture coordinates (Texture's convention), or
               None for a mesh without them.
    Flat normals come from `face_normals()`. Sharp-edged shapes (box, stairs) are built
    with unshared vertices per face, so their vertex normals are already flat.
    """

    positions: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    uvs: Optional[np.ndarray] = None

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def face_normals(self) -> np.ndarray:
        """(M, 3) float64 unit geometric normals (zero for degenerate triangles)."""
        p = self.positions[self.triangles]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    def plane(self, tol: float = PLANE_TOL) -> Optional[np.ndarray]:
        """The plane (a, b, c, d), unit normal facing the front side, with a·x+b·y+c·z+d = 0
        for every vertex (within `tol` relative to the mesh size), or None if not planar.
        At the default `tol` the fit is made once per mesh (a mesh's arrays are never
        changed in place) and each call gets its own copy."""
        if tol != PLANE_TOL:
            return self._fit_plane(tol)
        found = self.__dict__.get("_plane")
        if found is None:
            found = (self._fit_plane(tol),)
            object.__setattr__(self, "_plane", found)  # frozen: the memo is not a field
        return None if found[0] is None else found[0].copy()

    def _fit_plane(self, tol: float) -> Optional[np.ndarray]:
        fn = self.face_normals()
        areas = np.linalg.norm(
            np.cross(
                self.positions[self.triangles[:, 1]] - self.positions[self.triangles[:, 0]],
                self.positions[self.triangles[:, 2]] - self.positions[self.triangles[:, 0]],
            ),
            axis=1,
        )
        if areas.sum() <= 0:
            return None
        n = (fn * areas[:, None]).sum(axis=0)
        if np.linalg.norm(n) <= 0:
            return None
        n = n / np.linalg.norm(n)
        d = -float(np.dot(n, self.positions.mean(axis=0)))
        extent = float(np.ptp(self.positions, axis=0).max()) or 1.0
        if np.abs(self.positions @ n + d).max() > tol * extent:
            return None
        return np.array([n[0], n[1], n[2], d])


@dataclass(frozen=True, eq=False)
class Object:
    """A shape placed in the world.

    shape:     the shape kind ("plane", "box", "sphere", "icosphere", "cylinder", "torus",
               "stairs", "mesh") and `params` its parameters as written in the scene file.
    transform: (4, 4) float64 world-from-object matrix.
    mesh:      the mesh in world space (transform applied; normals by the normal matrix).
    role:      "occluder", "receiver", "both" or "auto" (techniques infer it).
    """

    name: str
    shape: str
    params: Mapping[str, object]
    transform: np.ndarray
    material: str
    mesh: Mesh
    role: str = "auto"

    @property
    def plane(self) -> Optional[np.ndarray]:
        return self.mesh.plane()


@dataclass(frozen=True, eq=False)
class Environment:
    """A distant environment as an equirectangular image in Mitsuba's `envmap` mapping
    (see scenes.envmaps). image: (H, W, 3) float32 linear RGB radiance, already scaled."""

    kind: str  # "file" | "sky" | "checker"
    image: np.ndarray
    params: Mapping[str, object] = field(default_factory=dict)
    path: Optional[str] = None


@dataclass(frozen=True, eq=False)
class Scene:
    """A whole scene: what both renderers draw.

    `name` is the scene's identity in results (records, report, thresholds); `features`
    is what `scenes.features.infer_features` finds in the content (the loader sets it;
    a scene built by hand, or changed with `dataclasses.replace`, carries what it was
    given)."""

    name: str
    purpose: str
    features: tuple[str, ...]
    camera: Camera
    lights: tuple[Light, ...]
    materials: Mapping[str, Material]
    objects: tuple[Object, ...]
    environment: Optional[Environment] = None
    ambient: Vec3 = (0.0, 0.0, 0.0)
    path: Optional[str] = None

    def material_of(self, obj: Object) -> Material:
        return self.materials[obj.material]
