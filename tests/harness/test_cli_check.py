"""`penumbra check`: exit codes through the command line."""
from __future__ import annotations

import json

from clitools import assert_user_error

RECORD = {"scene": "box_on_plane", "technique": "shadow_volume", "params": {}, "shading": "phong",
          "metrics": {"edge_error": 0.001, "within_noise": {}}, "time_s": {"total": 0.1}, "passes": [],
          "reference": {"noise_floor": 0.001}}


def write(tmp_path, limit):
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"records": [RECORD]}))
    thresholds = tmp_path / "t.toml"
    thresholds.write_text(f'[[threshold]]\nscene = "box_on_plane"\ntechnique = "shadow_volume"\n'
                          f'metric = "edge_error"\nmax = {limit}\n')
    return results, thresholds


def test_check_passes_fails_and_writes_junit(penumbra, tmp_path):
    results, thresholds = write(tmp_path, 0.02)
    ok = penumbra("check", results, "--thresholds", thresholds, "--junit", tmp_path / "j.xml")
    assert ok.rc == 0 and "PASS" in ok.out and (tmp_path / "j.xml").exists()
    results, thresholds = write(tmp_path, 0.0001)
    bad = penumbra("check", results, "--thresholds", thresholds, "--json")
    assert bad.rc == 1 and bad.json()["checks"][0]["status"] == "fail"


def test_check_bad_input_is_one_line(penumbra, tmp_path):
    results, _ = write(tmp_path, 0.02)
    assert_user_error(penumbra("check", results, "--thresholds", tmp_path / "missing.toml"), "missing.toml")


def test_check_fail_percent_and_strict(penumbra, tmp_path):
    results, thresholds = write(tmp_path, 0.0001)
    assert penumbra("check", results, "--thresholds", thresholds, "--fail-percent", "100").rc == 0
    assert_user_error(penumbra("check", results, "--thresholds", thresholds, "--fail-percent", "-1"), "--fail-percent")
    thresholds.write_text('[[threshold]]\nscene = "box_on_plane"\ntechnique = "shadow_volume"\n'
                          'metric = "edge_error"\nmax = { warn = 0.0005, fail = 0.002 }\n')
    warned = penumbra("check", results, "--thresholds", thresholds)
    assert warned.rc == 0 and "WARN box_on_plane/shadow_volume edge_error" in warned.out
    assert penumbra("check", results, "--thresholds", thresholds, "--strict").rc == 1
