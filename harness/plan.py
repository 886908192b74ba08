"""Planning `penumbra run`: which cases run, grouped into units, and which are skipped.

Work is planned in units: the cases of one (scene, technique, shading) group, run in one
worker with one `PassMemo`, so a sweep over a parameter that does not change a pass
reuses it (a bias or PCF sweep renders the light's depth once; every sweep draws the
camera pass once) and the records say so. A technique that does not apply to a scene
(`applies`: what it NEEDS of the scene's inferred features) is recorded as skipped with
the reason without any work. Scenes are loaded once, by the planner, and units carry the
scene content (not paths) to the workers (harness/worker.py).
"""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass

from .suite import Suite, case_key

#: The lights a hard-shadow technique casts from: every kind (a rect or sphere area light
#: as a point at its centre).
LIGHTS = ("point_light", "spot_light", "directional_light", "area_light")

#: What a technique needs of a scene's features (scenes.features.infer_features, which
#: the loader puts on the Scene): every group, each met by any one of its features.
#: () : every scene.
NEEDS = {
    "forward": (),
    "planar": (("planar_receiver",), LIGHTS),  # a plane to project onto, a light to project from
    "shadow_texture": (LIGHTS,),
    "shadow_volume": (LIGHTS,),
    "shadow_map": (LIGHTS,),
    "vsm": (LIGHTS,),
    "esm": (LIGHTS,),
    "msm": (LIGHTS,),
    "csm": (("directional_light",),),  # cascades split a directional light's map
    "multi_light": (("area_light",),),
    "plateaus": (("planar_receiver",), ("area_light",)),  # soft *planar* shadows
    "planar_layers": (("planar_receiver",), ("area_light",)),
    "pcss": (("area_light",),),
    "soft_shadow_volume": (("area_light",),),  # without one it is shadow_volume
    "mirror": (("mirror",),),
    # environment mapping: a curved mirror, and an environment for it to reflect
    "cubemap": (("reflective_curved",), ("environment",)),
    "spheremap": (("reflective_curved",), ("environment",)),
    "equirect": (("reflective_curved",), ("environment",)),
}


def needs(technique: str) -> tuple:
    """The NEEDS groups of a technique; a composition `reflection+shadow` needs both
    parts' groups."""
    return tuple(group for part in technique.split("+") for group in NEEDS.get(part, ()))


def applies(technique: str, features) -> str | None:
    """None when `technique` applies to a scene with `features`, else the reason, naming
    each unmet group of NEEDS: "the scene has none of: a, b; and none of: c". A
    technique without an entry applies everywhere."""
    have = set(features)
    unmet = list(dict.fromkeys(", ".join(group) for group in needs(technique) if not have & set(group)))
    if not unmet:
        return None
    return "the scene has none of: " + "; and none of: ".join(unmet)


# --- planning ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Unit:
    """The cases of one (scene, technique, shading) group: run together in one worker
    with one PassMemo. scene: the loaded Scene (its content travels with the unit);
    cases: ((index in the suite, Case), …); settings: the reference settings;
    scene_params: the scene parameters its scene was loaded with (((path, value), …),
    () for the scene as written; the scene's name then says them)."""

    scene_name: str
    scene: object
    technique: str
    shading: str
    cases: tuple
    settings: object
    scene_params: tuple = ()

    @functools.cached_property
    def key(self) -> str:
        """A stable name of the unit's work (journal file name): its cases, settings and
        the scene's content, so --resume reuses a unit only for an unchanged scene."""
        from .ground_truth import scene_hash

        body = repr([case_key(c) for _, c in self.cases]) + repr(self.settings) + scene_hash(self.scene)
        return hashlib.sha256(body.encode()).hexdigest()[:20]


def plan(suite: Suite) -> tuple[list[Unit], list[tuple[int, dict]]]:
    """(units to run, [(case index, skip record)]): every scene loaded once at the suite
    size; a record's scene is the scene's `name`; techniques that do not apply to a scene
    (its inferred features, `applies`) become skip records. Two different scenes with one
    name are a SuiteError naming both files, before any work."""
    from scenes import load

    from .reference import ReferenceSettings
    from .suite import check_names

    settings = ReferenceSettings(spp=suite.spp, seeds=suite.seeds, area_samples=suite.area_samples,
                                 seed=suite.reference_seed)
    scenes: dict = {}  # (scene ref, scene params) -> Scene
    for case in suite.cases:
        at = (case.scene, case.scene_params)
        if at not in scenes:
            scenes[at] = load(case.scene, width=suite.size, height=suite.size, params=case.scene_params)
    check_names(scenes.values())
    groups: dict = {}
    skips = []
    for index, case in enumerate(suite.cases):
        at = (case.scene, case.scene_params)
        reason = applies(case.technique, scenes[at].features)
        if reason:
            skips.append((index, {"scene": scenes[at].name, "technique": case.technique,
                                  "params": dict(case.params), "skipped": reason,
                                  **scene_fields(scenes[at].name, case.scene_params)}))
            continue
        groups.setdefault((at, case.technique, case.shading), []).append((index, case))
    units = [Unit(scenes[at].name, scenes[at], t, sh, tuple(members), settings, at[1])
             for (at, t, sh), members in groups.items()]
    return units, skips


def scene_fields(name: str, scene_params: tuple) -> dict:
    """What a record of a scene variant (its scene's `name`: "file's name[params]")
    carries besides that name: {"scene_base": the file's scene name, "scene_params":
    {path: value}} ({} for a scene as written). Vectors are lists, as in the file."""
    from scenes.scene_params import variant_name

    if not scene_params:
        return {}
    return {"scene_base": name.removesuffix(variant_name("", scene_params)),
            "scene_params": {k: list(x) if isinstance(x, tuple) else x for k, x in scene_params}}


def with_scene_fields(record: dict, scene_params: tuple) -> dict:
    """A record of a scene variant with `scene_fields` right after its "scene" key (the
    record as it is for a scene as written)."""
    if not scene_params:
        return record
    out = {}
    for k, x in record.items():
        out[k] = x
        if k == "scene":
            out.update(scene_fields(str(x), scene_params))
    return out
