"""Small scene files for the planner and `penumbra scenes FILE` tests: a floor and a box
under one light, written where a test wants them (any folder, any file name)."""
from __future__ import annotations

from pathlib import Path

LIGHTS = {
    "point": 'type = "point"\nposition = [0, 5, 0]\nintensity = [10, 10, 10]',
    "rect": 'type = "rect"\nposition = [0, 4, 0]\nu = [1, 0, 0]\nv = [0, 0, 1]\nradiance = [5, 5, 5]',
}

TEMPLATE = """\
name = "{name}"
purpose = "A box over a floor."
{features}
[camera]
origin = [0, 4, 8]
target = [0, 0, 0]
fov_y = 45
near = 0.1
far = 100
width = 32
height = 32

[materials.grey]
albedo = [0.8, 0.8, 0.8]

[materials.chrome]
albedo = [0.02, 0.02, 0.02]
mirror = [0.9, 0.9, 0.9]
{lights}
[[objects]]
name = "floor"
shape = "plane"
material = "grey"
size = [10, 10]

[[objects]]
name = "box"
shape = "{box_shape}"
material = "{box_material}"
{box_size}
translate = [0, 1, 0]
{environment}"""


def write_scene(path: Path, name: str = "floor_and_box", *, features: list | None = None, light: str | None = "point",
                box: float = 1.0, chrome_ball: bool = False, environment: bool = False) -> Path:
    """Write a scene file at `path` (folders made) and return the path. features: the
    `features` line to declare (None: no line); light: "point", "rect" or None;
    box: the box's edge (two scenes differing only in it are different content);
    chrome_ball: a mirror sphere instead of the box; environment: a checker sky."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    feats = "" if features is None else "features = [" + ", ".join(f'"{f}"' for f in features) + "]"
    text = TEMPLATE.format(
        name=name, features=feats,
        lights=f"\n[[lights]]\n{LIGHTS[light]}\n" if light else "",
        box_shape="sphere" if chrome_ball else "box",
        box_material="chrome" if chrome_ball else "grey",
        box_size=f"radius = {box / 2}" if chrome_ball else f"size = [{box}, {box}, {box}]",
        environment=('\n[environment]\ntype = "checker"\nwidth = 16\nheight = 8\nsquares_u = 4\nsquares_v = 2\n'
                     if environment else ""),
    )
    path.write_text(text)
    return path


FLOOR_BOX = """\
name = "{name}"
purpose = "a box over a floor under one light (test)"

[camera]
origin = {eye}
target = [0, 0.5, 0]
fov_y = 50
near = 0.05
far = 100
width = {size}
height = {size}

[materials.floor]
albedo = {floor_albedo}
mirror = {floor_mirror}

[materials.grey]
albedo = {box_albedo}

[[lights]]
name = "key"
{light}

[[objects]]
name = "floor"
shape = "plane"
material = "floor"
size = [10, 10]

[[objects]]
name = "box"
shape = "box"
material = "grey"
size = [{box}, {box}, {box}]
translate = [0, {box_y}, 0]
"""


def write_floor_box(path: Path, name: str, light: str, *, eye: str = "[0, 3, 5]", size: int = 48,
                    floor_albedo: str = "[0.8, 0.8, 0.8]", floor_mirror: str = "[0, 0, 0]",
                    box_albedo: str = "[0.7, 0.5, 0.3]", box: float = 1.0, box_y: float = 1.0) -> Path:
    """Write a floor (a 10 m plane, its own material) and a box (edge `box`, centre at
    height `box_y`) lit by the light whose TOML lines are `light` (named "key"), seen
    from `eye` towards (0, 0.5, 0); returns the path."""
    path = Path(path)
    path.write_text(FLOOR_BOX.format(name=name, light=light, eye=eye, size=size, floor_albedo=floor_albedo,
                                     floor_mirror=floor_mirror, box_albedo=box_albedo, box=box, box_y=box_y))
    return path
