"""`penumbra stress`: every case with its bound in stress.json and its report; exit 1
when a bound breaks."""
from __future__ import annotations

import json

import pytest

from harness import cli
from harness.stress import StressResult

pytestmark = pytest.mark.mitsuba


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PENUMBRA_CACHE", str(tmp_path / "cache"))


def test_quick_stress_writes_every_case_and_its_report(tmp_path, cache, capsys):
    rc = cli.main(["stress", "--quick", "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    body = json.loads((tmp_path / "o" / "stress.json").read_text())
    assert rc == (1 if body["broken"] else 0)
    assert body["cases"] == len(body["results"]) >= 40
    groups = {r["group"] for r in body["results"]}
    assert {"depth range", "camera depth", "grazing light", "planar singular", "shadow volume eye", "sphere map",
            "cube map", "offset/scale", "degenerate triangles", "mirrors"} == groups  # every study of issue 8
    assert body["holding"] + body["broken"] == body["cases"]
    for r in body["results"]:
        assert r["bound"] and isinstance(r["holds"], bool)
    assert f"{body['cases']} cases, {body['holding']} hold" in out
    html = (tmp_path / "o" / "stress" / "index.html").read_text()
    assert html.count("<tr") >= body["cases"]


def test_a_broken_bound_exits_1_and_is_listed(tmp_path, cache, capsys, monkeypatch):
    import harness.stress as stress
    import harness.stress_shadows as shadows

    broken = StressResult("grazing light", "made-up case", "acne_rate ≤ 0.01", 0.5, 0.01, False, {"bias": 0.0})
    monkeypatch.setattr(stress, "GROUPS", ("stress_shadows",))
    monkeypatch.setattr(shadows, "run", lambda ctx: [broken])
    rc = cli.main(["stress", "--quick", "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert rc == 1
    assert "FAIL grazing light: made-up case: 0.5" in out
    body = json.loads((tmp_path / "o" / "stress.json").read_text())
    assert body["broken"] == 1 and body["results"][0]["value"] == 0.5
