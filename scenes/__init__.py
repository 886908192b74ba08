"""penumbra's renderer-neutral scene model, TOML loader, procedural meshes and
environment maps, and the built-in scene library (scenes/library/*.toml).

    import scenes
    scene = scenes.load("box_on_plane")          # or a path to a .toml file
    for name, path in scenes.library(): ...
"""
from .features import infer_features
from .loader import SceneError, library, load
from .model import (
    FEATURES, Camera, DirectionalLight, Environment, Light, Material, Mesh, Object,
    PointLight, RectLight, Scene, SphereLight, SpotLight,
)

__all__ = [
    "load", "library", "SceneError", "infer_features", "FEATURES",
    "Camera", "PointLight", "SpotLight", "DirectionalLight", "RectLight", "SphereLight",
    "Light", "Material", "Mesh", "Object", "Environment", "Scene",
]
