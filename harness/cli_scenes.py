"""`penumbra scenes`: the scene library, or one scene file checked and described."""
from __future__ import annotations

import json
from pathlib import Path

from .cli_common import UserError, load_scene


#: A light's `type` in a scene file, by its model class name.
_LIGHT_TYPES = {"PointLight": "point", "SpotLight": "spot", "DirectionalLight": "directional",
                "RectLight": "rect", "SphereLight": "sphere"}


def scene_info(scene) -> dict:
    """What `penumbra scenes FILE` shows: the scene's name, file, purpose, inferred
    features, objects, lights, and for every registered technique whether `penumbra run`
    runs it on this scene or skips it, and why (harness.plan.applies)."""
    from rasterizer import registry

    from .plan import applies

    techniques = []
    for name in sorted(registry()):
        reason = applies(name, scene.features)
        techniques.append({"technique": name, "applies": reason is None, "reason": reason})
    return {
        "name": scene.name, "path": str(Path(scene.path).resolve()), "purpose": scene.purpose,
        "features": list(scene.features),
        "objects": [{"name": o.name, "shape": o.shape, "material": o.material, "triangles": o.mesh.n_triangles}
                    for o in scene.objects],
        "lights": [{"name": light.name, "type": _LIGHT_TYPES[type(light).__name__]} for light in scene.lights],
        "environment": scene.environment.kind if scene.environment is not None else None,
        "techniques": techniques,
    }


def _print_scene_info(info: dict) -> None:
    def table(rows):
        widths = [max(len(str(c)) for c in column) for column in zip(*rows)]
        for row in rows:
            print("  " + "  ".join(f"{str(c):<{w}}" for c, w in zip(row, widths)).rstrip())

    print(f"{info['name']}  {info['path']}")
    print(f"  {info['purpose']}")
    print(f"features: {', '.join(info['features']) or '(none)'}")
    print("objects:")
    table([(o["name"], o["shape"], o["material"], f"{o['triangles']} triangles") for o in info["objects"]])
    print("lights:" if info["lights"] else "lights: (none)")
    table([(light["name"] or f"lights[{i}]", light["type"]) for i, light in enumerate(info["lights"])])
    print(f"environment: {info['environment'] or '(none)'}")
    print("techniques:")
    table([(t["technique"], "runs" if t["applies"] else f"skipped: {t['reason']}") for t in info["techniques"]])


def cmd_scenes(args) -> int:
    from scenes import SceneError, library, load

    if args.scene is not None:  # one scene file (or library name): validate and describe it
        info = scene_info(load_scene(args.scene))
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            _print_scene_info(info)
        return 0
    rows = []
    for name, path in library():
        try:
            scene = load(path)
        except SceneError as exc:  # a broken library file is our bug, but say which
            raise UserError(str(exc)) from None
        rows.append({"name": name, "path": str(path), "purpose": scene.purpose, "features": list(scene.features)})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        width = max(len(r["name"]) for r in rows)
        for r in rows:
            print(f"{r['name']:<{width}}  {r['purpose']}")
            print(f"{'':<{width}}  features: {', '.join(r['features'])}")
    return 0
