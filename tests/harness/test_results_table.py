"""results.csv (harness.results_csv) and `penumbra diff` (harness.diff): the records as a
table that pandas and `penumbra check` read, and two runs compared beyond the noise."""
from __future__ import annotations

import json

import numpy as np
import pytest

from harness.diff import compare_records, diff_runs, exit_code
from harness.results_csv import csv_text, read_records
from harness.run import run, tuned
from harness.suite import Case, Suite


def _rec(scene="box_on_plane", technique="shadow_map", params=None, ref="ref-a", **metrics):
    return {"scene": scene, "technique": technique, "shading": "phong", "params": dict(params or {"bias": 0.001}),
            "metrics": {**metrics, "within_noise": {k: False for k in metrics}},
            "noise_floors": {"relmse": 1e-3}, "counts": {k: 1000 for k in metrics},
            "time_s": {"total": 0.01}, "work": {"triangles": 12}, "reference": {"key": ref, "spp": 64}}


def test_the_table_reads_back_as_the_records_it_was_written_from():
    recs = [_rec(acne_rate=0.01, relmse=0.2), _rec(technique="forward", params={}, relmse=0.5, acne_rate=None),
            {**_rec(scene="ball[objects.ball.rings=8]", relmse=0.3), "scene_base": "ball",
             "scene_params": {"objects.ball.rings": 8, "lights.key.position": [0.0, 4.0, 1.5]}}]
    back = read_records(csv_text(recs))
    for a, b in zip(recs, back):
        assert a["metrics"] == b["metrics"] and a["params"] == b["params"] and a["work"] == b["work"]
        assert a.get("scene_params") == b.get("scene_params") and a["reference"] == b["reference"]
    assert "acne_rate" not in back[2]["metrics"]       # a metric the record does not have stays absent
    assert back[1]["metrics"]["acne_rate"] is None     # one it has without a value stays None
    import io

    import pandas as pd

    table = pd.read_csv(io.StringIO(csv_text(recs)))
    assert len(table) == len(recs) and table["metric.relmse"].tolist() == [0.2, 0.5, 0.3]
    assert table["scene_param.objects.ball.rings"].isna().tolist() == [True, True, False]


@pytest.mark.parametrize("text, problem", [("", "empty file"), ("technique\nx\n", "no 'scene' column"),
                                           ("scene,technique\na,b,c\n", "line 2")])
def test_a_malformed_table_is_one_line_for_check(tmp_path, text, problem):
    from harness.check import CheckError, load_results

    path = tmp_path / "results.csv"
    path.write_text(text)
    with pytest.raises(CheckError, match=problem):
        load_results(path)


def test_one_reference_judges_any_change_two_references_their_noise():
    old = _rec(relmse=0.2, acne_rate=0.01, flip=0.1)
    same = compare_records(old, _rec(relmse=0.2 + 1e-5, acne_rate=0.01, flip=0.1))
    assert [r["metric"] for r in same if r["worse"]] == ["relmse"]
    other = compare_records(old, _rec(ref="ref-b", relmse=0.2 + 1e-3, acne_rate=0.01, flip=0.11))
    assert not any(r["worse"] for r in other)        # within 2 × relMSE's floor; flip: no floor
    assert [r["metric"] for r in other if r["unresolved"]] == ["flip"]
    far = compare_records(old, _rec(ref="ref-b", relmse=0.21, acne_rate=0.02, flip=0.1))
    assert {r["metric"] for r in far if r["worse"]} == {"relmse", "acne_rate"}
    better = compare_records(old, _rec(relmse=0.1, acne_rate=0.0, flip=0.05))
    assert not any(r["worse"] for r in better) and all(r["beyond_noise"] for r in better)
    gone = compare_records(old, _rec(relmse=0.2, acne_rate=0.01))  # flip no longer measured: worse
    assert [r["metric"] for r in gone if r["worse"]] == ["flip"]


def test_records_only_one_run_has_are_listed_and_do_not_fail():
    old = [_rec(acne_rate=0.0), _rec(technique="shadow_volume", acne_rate=0.0)]
    new = [_rec(acne_rate=0.0), _rec(technique="pcss", acne_rate=0.0)]
    result = diff_runs(old, new)
    assert exit_code(result) == 0 and len(result["matched"]) == 1
    assert result["new"] == ["box_on_plane · pcss (bias=0.001) · phong"]
    assert result["removed"] == ["box_on_plane · shadow_volume (bias=0.001) · phong"]


@pytest.mark.mitsuba
def test_diff_names_the_one_record_a_lost_bias_made_worse(penumbra, tmp_path, monkeypatch):
    """Two runs of a suite, the second with the shadow map's bias lost inside the
    technique (its params unchanged): diff exits 1 naming that record only; identical
    runs exit 0; results.csv has one row per record and `check` reads it."""
    import pandas as pd

    import rasterizer.techniques.shadow_map as shadow_map

    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))
    cases = (Case("box_on_plane", "shadow_map", tuned("box_on_plane", "shadow_map")),
             Case("box_on_plane", "shadow_volume"), Case("stairs", "shadow_volume"), Case("stairs", "forward"))
    suite = Suite(cases, size=48, spp=8, seeds=2, area_samples=4)
    run(suite, tmp_path / "a", jobs=1)
    run(suite, tmp_path / "b", jobs=1)
    real = shadow_map.lookup
    monkeypatch.setattr(shadow_map, "lookup", lambda sm, p, n, bias, *a, **k: real(sm, p, n, 0.0 * np.asarray(bias),
                                                                                   *a, **k))
    run(suite, tmp_path / "c", jobs=1)

    same = penumbra("diff", tmp_path / "a", tmp_path / "b" / "results.csv", "--json")
    assert same.rc == 0 and same.json()["worse"] == [], same.out
    worse = penumbra("diff", tmp_path / "a", tmp_path / "c", "--out", tmp_path / "d", "--json")
    assert worse.rc == 1, worse.out
    body = worse.json()
    assert {w["record"] for w in body["worse"]} == {
        "box_on_plane · shadow_map (" + ", ".join(f"{k}={v}" for k, v in sorted(
            json.loads((tmp_path / "a" / "results.json").read_text())["records"][0]["params"].items())) + ") · phong"}
    assert {"acne_rate", "acne_mae"} <= {w["metric"] for w in body["worse"]}
    page = (tmp_path / "d" / "index.html").read_text()
    assert "box_on_plane · shadow_map" in page and page.count("<img") == 3  # old | new | reference
    table = pd.read_csv(tmp_path / "a" / "results.csv")
    assert len(table) == len(cases) and {"scene", "technique", "metric.acne_rate", "time_s.total"} <= set(table)
    (tmp_path / "t.toml").write_text('[[threshold]]\nscene = "box_on_plane"\ntechnique = "shadow_volume"\n'
                                     'metric = "acne_rate"\nmax = 0.001\n')
    verdicts = [penumbra("check", tmp_path / "a" / name, "--thresholds", tmp_path / "t.toml", "--json")
                for name in ("results.json", "results.csv")]
    assert [v.rc for v in verdicts] == [0, 0] and verdicts[0].json() == verdicts[1].json()


def test_diff_mistakes_are_one_line(penumbra, tmp_path):
    from clitools import assert_user_error

    assert_user_error(penumbra("diff", tmp_path / "nope.json", tmp_path / "nope.json"), "nope.json")
    (tmp_path / "bad.json").write_text("{not json")
    assert_user_error(penumbra("diff", tmp_path / "bad.json", tmp_path / "bad.json"), "bad.json", "not valid JSON")
    assert_user_error(penumbra("diff", tmp_path, tmp_path), "a folder without results.json")
