"""`harness.compare`: the boundary band every default path measures with is the one
docs/metrics.md documents (no Mitsuba: the calls into `compare` are intercepted)."""
from __future__ import annotations

import argparse
import dataclasses
import inspect
import re
from pathlib import Path

import pytest

import scenes
from harness import cli, compare as compare_mod, metrics, plan, tune, worker
from harness.reference import ReferenceSettings
from harness.suite import Case

DOCS = Path(__file__).resolve().parents[2] / "docs" / "metrics.md"


def documented_band_px() -> float:
    """The band radius docs/metrics.md states: "… within `band_px` = N px …"."""
    found = re.findall(r"`band_px`\s*=\s*([0-9.]+)\s*px", DOCS.read_text())
    assert len(found) == 1, found
    return float(found[0])


def default_of(func, name: str = "band_px"):
    return inspect.signature(func).parameters[name].default


class Intercepted(Exception):
    """Raised by the stand-in for `compare` once it has seen its arguments."""


def intercept_compare(monkeypatch) -> list:
    """Replace harness.compare.compare by a spy that records the band_px the call would
    use (its own or the real signature's default) and stops the caller there."""
    real = compare_mod.compare
    seen = []

    def spy(*args, **kwargs):
        bound = inspect.signature(real).bind(*args, **kwargs)
        bound.apply_defaults()
        seen.append(bound.arguments["band_px"])
        raise Intercepted

    monkeypatch.setattr(compare_mod, "compare", spy)
    return seen


def test_the_documented_band_is_the_default_of_compare_and_of_every_default_path(monkeypatch, tmp_path):
    band = documented_band_px()
    assert band > 0
    # compare() itself, the metric functions and the report's classification map (whose
    # band harness.run computes with metrics.boundary_band at compare's default).
    assert default_of(compare_mod.compare) == band
    for f in (metrics.boundary_band, metrics.acne_rate, metrics.leak_rate, metrics.edge_error, metrics.acne_mae,
              metrics.leak_mae, metrics.hard_shadow_metrics):
        assert default_of(f) == band, f.__name__
    from reports import SceneImages
    from reports import images as report_images

    assert not hasattr(report_images, "boundary_band")  # one band: harness.metrics'
    assert {f.name: f.default for f in dataclasses.fields(SceneImages)}["band_px"] == band
    # The tuner (which chose the default suite's shadow-map biases) measures with it too.
    assert default_of(tune.BiasProblem.__init__) == band
    for f in (tune.tune_bias, tune.measure, tune.tune_samples):
        assert default_of(f) == band, f.__name__

    # The suite runner's call into compare (worker.execute), with Mitsuba stood in for.
    seen = intercept_compare(monkeypatch)
    import harness.variant as variant

    monkeypatch.setattr(variant, "choose_variant", lambda: None)
    monkeypatch.setattr(variant, "activate", lambda choice: None)
    monkeypatch.setattr(worker, "warm_up", lambda unit: None)
    scene = scenes.load("box_on_plane", 16, 16)
    unit = plan.Unit(scene.name, scene, "shadow_map", "phong", ((0, Case("box_on_plane", "shadow_map")),),
                    ReferenceSettings())
    with pytest.raises(Intercepted):
        worker.execute(unit, str(tmp_path / "cache"))
    assert seen == [band]

    # The command line: no subcommand has a band option, and `penumbra compare` passes none.
    parser = cli.build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert "compare" in sub.choices and "tune" in sub.choices
    for name, p in sub.choices.items():
        assert not [a.dest for a in p._actions if "band" in a.dest], name
    monkeypatch.setattr(cli, "activate_mitsuba", lambda: (None, None))
    monkeypatch.setattr(cli, "reference_cache", lambda: None)
    with pytest.raises(Intercepted):
        cli.main(["compare", "box_on_plane", "--technique", "shadow_map", "--width", "16", "--height", "16"])
    assert seen == [band, band]
