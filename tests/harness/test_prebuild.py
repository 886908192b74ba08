"""harness.prebuild: the numba kernels compiled up front, one render per case."""
from __future__ import annotations

from harness import prebuild, worker
from harness.plan import plan
from harness.run import default_suite


def test_the_groups_hold_every_case_of_the_quick_suite_once_one_technique_each():
    units, _ = plan(default_suite(quick=True))
    groups = prebuild._groups()
    assert all(len({u.technique for u in g}) == 1 for g in groups)
    assert len({g[0].technique for g in groups}) == len(groups)
    seen = [(u.scene_name, u.technique, u.shading, index) for g in groups for u in g for index, _ in u.cases]
    assert sorted(seen) == sorted((u.scene_name, u.technique, u.shading, i) for u in units for i, _ in u.cases)
    assert [len(g) for g in groups] == sorted((len(g) for g in groups), reverse=True)


def test_warm_renders_each_case_alone(monkeypatch):
    calls = []
    monkeypatch.setattr(worker, "warm_up", lambda unit: calls.append(unit.cases))
    units = [u for u in plan(default_suite(quick=True))[0] if len(u.cases) > 1][:2]
    assert prebuild._warm(units) == sum(len(u.cases) for u in units) == len(calls)
    assert calls == [(case,) for u in units for case in u.cases]


def test_prebuild_runs_every_case_in_worker_processes(capsys):
    """End to end in one spawned process (the kernels are cached by setup's prebuild: it
    only loads them)."""
    units, _ = plan(default_suite(quick=True))
    assert prebuild.main(["--jobs", "1"]) == 0
    line = capsys.readouterr().out
    cases = sum(len(u.cases) for u in units)
    assert line.startswith(f"prebuild: the numba kernels of {cases} suite cases and bench raster"), line
