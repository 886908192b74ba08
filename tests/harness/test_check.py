"""harness.check: thresholds TOML validation, evaluation, JUnit XML, exit codes."""
from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import pytest

from harness.check import (CheckError, Threshold, evaluate, exit_code, format_lines, format_result, load_results,
                           load_thresholds, parse_thresholds, run_check, write_junit)


def record(scene="box_on_plane", technique="shadow_map", params=None, noisy=(), shading="blinn_phong", **metrics):
    metrics = dict(metrics)
    metrics["within_noise"] = {name: (name in noisy) for name in metrics}
    return {"scene": scene, "technique": technique, "params": params or {}, "shading": shading,
            "metrics": metrics, "time_s": {"total": 0.1}, "passes": [], "reference": {"noise_floor": 0.001}}


def th(metric="acne_rate", scene="*", technique="*", **kw):
    limits = {f: kw.pop(f) for f in ("max", "mean", "p95") if f in kw}
    return Threshold(scene, technique, metric, limits, kw.pop("params", {}), kw.pop("shading", None))


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def results_file(tmp_path, records, name="results.json"):
    return write(tmp_path, name, json.dumps({"records": records, "environment": {"cpu": "x"}}))


GOOD = """
[[threshold]]
scene = "box_on_plane"
technique = "shadow_volume"
metric = "edge_error"
max = 0.02

[[threshold]]
scene = "*"
technique = "shadow_map"
params = { slope_bias = 1.0 }
metric = "acne_rate"
mean = 0.01
"""


# ----------------------------------------------------------------- parse / validate


def test_parse_good_file(tmp_path):
    ts = load_thresholds(write(tmp_path, "t.toml", GOOD))
    assert [(t.scene, t.technique, t.metric, t.limits, t.params) for t in ts] == [
        ("box_on_plane", "shadow_volume", "edge_error", {"max": 0.02}, {}),
        ("*", "shadow_map", "acne_rate", {"mean": 0.01}, {"slope_bias": 1.0})]
    assert ts[1].key == "threshold[1]"


BAD = [
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax=1\ncolour="x"\n', "threshold[0].colour", "unknown key"),
    ('title="x"\n[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax=1\n', "title", "unknown key"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax="0.1"\n', "threshold[0].max", "must be a number"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax=true\n', "threshold[0].max", "must be a number"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmean=nan\n', "threshold[0].mean", "must be finite"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\np95=inf\n', "threshold[0].p95", "must be finite"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax=-0.1\n', "threshold[0].max", "must be >= 0"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\n', "threshold[0]", "needs a limit"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax={warn=0.2, fail=0.1}\n', "threshold[0].max.warn",
     "must be <= fail"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax={warm=0.2}\n', "threshold[0].max.warm", "unknown key"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmean={}\n', "threshold[0].mean", "needs a level"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax={fail=nan}\n', "threshold[0].max.fail", "must be finite"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax={warn=-1}\n', "threshold[0].max.warn", "must be >= 0"),
    ('[[threshold]]\nscene="a"\nmetric="m"\nmax=1\n', "threshold[0]", "missing required key 'technique'"),
    ('[[threshold]]\nscene=3\ntechnique="b"\nmetric="m"\nmax=1\n', "threshold[0].scene", "non-empty string"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax=1\nparams={bias=[1,2]}\n',
     "threshold[0].params.bias", "number, string or bool"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax=1\nparams={bias=nan}\n',
     "threshold[0].params.bias", "must be finite"),
    ('[[threshold]]\nscene="a"\ntechnique="b"\nmetric="m"\nmax=1\nparams=3\n', "threshold[0].params", "must be a table"),
    ('threshold = 3\n', "threshold", "array of tables"),
    ('', None, "no [[threshold]] entries"),
    ('[[threshold]\n', None, "invalid TOML"),
]


@pytest.mark.parametrize("text,key,problem", BAD)
def test_bad_thresholds_one_line_with_file_and_key(tmp_path, text, key, problem):
    path = write(tmp_path, "t.toml", text)
    with pytest.raises(CheckError) as info:
        load_thresholds(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    if key is not None:
        assert msg.startswith(f"{path}: {key}: "), msg
    assert problem in msg
    assert isinstance(info.value, ValueError)


def test_missing_thresholds_file(tmp_path):
    with pytest.raises(CheckError, match=r"t\.toml: no such thresholds file"):
        load_thresholds(tmp_path / "t.toml")


@pytest.mark.parametrize("text,key,problem", [
    ("{not json", "", "not valid JSON"),
    ("[1, 2]", "", "must be a JSON object"),
    ('{"environment": {}}', "", "missing key 'records'"),
    ('{"records": 3}', "records", "must be a list"),
    ('{"records": [3]}', "records[0]", "must be an object"),
    ('{"records": [{"technique": "t", "metrics": {}}]}', "records[0].scene", "non-empty string"),
    ('{"records": [{"scene": "s", "technique": "t"}]}', "records[0].metrics", "must be an object"),
    ('{"records": [{"scene": "s", "technique": "t", "metrics": {"acne_rate": "x"}}]}',
     "records[0].metrics.acne_rate", "finite number or null"),
    ('{"records": [{"scene": "s", "technique": "t", "metrics": {"acne_rate": NaN}}]}',
     "records[0].metrics.acne_rate", "finite number or null"),
    ('{"records": [{"scene": "s", "technique": "t", "metrics": {"within_noise": {"a": 1}}}]}',
     "records[0].metrics.within_noise.a", "true or false"),
    ('{"records": [{"scene": "s", "technique": "t", "params": [], "metrics": {}}]}',
     "records[0].params", "must be an object"),
])
def test_bad_results_one_line(tmp_path, text, key, problem):
    path = write(tmp_path, "results.json", text)
    with pytest.raises(CheckError) as info:
        load_results(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {key}: " if key else f"{path}: "), msg
    assert problem in msg


def test_missing_results_file(tmp_path):
    with pytest.raises(CheckError, match=r"results\.json: no such results file"):
        load_results(tmp_path / "results.json")


def test_unknown_metric_is_an_error(tmp_path):
    path = write(tmp_path, "t.toml", '[[threshold]]\nscene="*"\ntechnique="*"\nmetric="acne_rat"\nmax=1\n')
    with pytest.raises(CheckError) as info:
        evaluate([record(acne_rate=0.1)], load_thresholds(path))
    assert str(info.value).startswith(f"{path}: threshold[0].metric: unknown metric 'acne_rat'")
    assert "acne_rate" in str(info.value)


def test_threshold_matching_no_record_is_an_error(tmp_path):
    path = write(tmp_path, "t.toml", '[[threshold]]\nscene="box_on_plane"\ntechnique="shadow_volume"\n'
                                     'metric="acne_rate"\nmax=1\n')
    with pytest.raises(CheckError) as info:
        evaluate([record(acne_rate=0.1)], load_thresholds(path))
    assert str(info.value).startswith(f"{path}: threshold[0]: matches no record")
    # matching records exist but none has the metric
    recs = [record(technique="shadow_volume", relmse=0.1), record(acne_rate=0.1)]
    with pytest.raises(CheckError, match=r"threshold\[0\]: none of the 1 matching record"):
        evaluate(recs, load_thresholds(path))


# ---------------------------------------------------------------------- evaluation


def test_pass_fail_and_margin():
    recs = [record(acne_rate=0.0123), record(scene="spheres", acne_rate=0.008)]
    fail, ok = evaluate(recs, [th(max=0.01)])
    assert fail["status"] == "fail" and fail["scene"] == "box_on_plane" and fail["technique"] == "shadow_map"
    assert fail["value"] == 0.0123 and fail["limit"] == 0.01 and fail["form"] == "max"
    assert fail["margin_pct"] == pytest.approx(23.0)
    assert ok["status"] == "pass" and ok["margin_pct"] == pytest.approx(-20.0)
    assert format_result(fail) == "FAIL box_on_plane/shadow_map acne_rate = 0.0123 > max 0.0100 (+23.0 %)"
    assert format_result(ok) == "PASS spheres/shadow_map acne_rate = 0.0080 <= max 0.0100 (-20.0 %)"
    for r in (fail, ok):
        assert {"scene", "technique", "metric", "form", "value", "limit", "margin_pct", "status", "detail"} <= set(r)


def test_equal_to_limit_passes_and_zero_limit():
    (r,) = evaluate([record(acne_rate=0.01)], [th(max=0.01)])
    assert r["status"] == "pass" and r["margin_pct"] == pytest.approx(0.0)
    (z,) = evaluate([record(acne_rate=0.0)], [th(max=0)])
    assert z["status"] == "pass" and z["margin_pct"] == 0.0
    (nz,) = evaluate([record(acne_rate=0.1)], [th(max=0)])
    assert nz["status"] == "fail" and nz["margin_pct"] is None
    assert format_result(nz).startswith("FAIL box_on_plane/shadow_map acne_rate = 0.1000 > max 0.0000")


def test_not_computed_is_a_failure():
    (r,) = evaluate([record(acne_rate=None)], [th(max=0.01)])
    assert r["status"] == "fail" and r["value"] is None and r["margin_pct"] is None
    assert "not computed" in r["detail"] and "not computed" in format_result(r)
    (m,) = evaluate([record(acne_rate=None), record(scene="s2", acne_rate=0.0)], [th(mean=1.0)])
    assert m["status"] == "fail" and "not computed in 1 of 2" in m["detail"]


def test_within_noise_cannot_fail():
    recs = [record(relmse=0.05, noisy=("relmse",)), record(scene="s2", relmse=0.001, noisy=("relmse",))]
    over, under = evaluate(recs, [th("relmse", max=0.01)])
    assert over["status"] == "cannot_resolve" and over["margin_pct"] == pytest.approx(400.0)
    assert format_result(over).startswith("CANNOT RESOLVE box_on_plane/shadow_map relmse = 0.0500 > max 0.0100")
    assert under["status"] == "pass"  # within noise but holding is a pass
    assert exit_code(evaluate(recs, [th("relmse", max=0.01)])) == 0


def test_mean_and_p95_forms():
    values = [0.0, 0.01, 0.02, 0.03, 0.1]
    recs = [record(scene=f"s{i}", acne_rate=v) for i, v in enumerate(values)]
    mean, p95 = evaluate(recs, [th(mean=0.03, p95=0.05)])
    assert mean["form"] == "mean" and mean["value"] == pytest.approx(0.032) and mean["records"] == 5
    assert mean["status"] == "fail" and mean["margin_pct"] == pytest.approx((0.032 - 0.03) / 0.03 * 100)
    # numpy linear interpolation: rank 0.95*4 = 3.8 -> 0.03 + 0.8*0.07
    assert p95["form"] == "p95" and p95["value"] == pytest.approx(0.086) and p95["status"] == "fail"
    assert mean["scene"] == "*" and mean["technique"] == "*"
    line = format_result(mean)
    assert line.startswith("FAIL */* acne_rate mean over 5 records = 0.0320 > mean 0.0300 (+6.7 %)"), line
    ok_mean, ok_p95 = evaluate(recs, [th(mean=0.04, p95=0.09)])
    assert ok_mean["status"] == ok_p95["status"] == "pass"


def test_aggregate_cannot_resolve_versus_fail():
    # with the noisy value at 0 the mean is 0.005 <= 0.01 -> cannot resolve
    recs = [record(acne_rate=0.03, noisy=("acne_rate",)), record(scene="s2", acne_rate=0.01)]
    (r,) = evaluate(recs, [th(mean=0.01)])
    assert r["status"] == "cannot_resolve" and r["value"] == pytest.approx(0.02)
    # the non-noisy value alone pushes it over -> a real failure
    recs = [record(acne_rate=0.03, noisy=("acne_rate",)), record(scene="s2", acne_rate=0.05)]
    (r,) = evaluate(recs, [th(mean=0.01)])
    assert r["status"] == "fail"


def test_wildcard_and_params_matching():
    recs = [record(scene="a", technique="shadow_map", params={"slope_bias": 1, "pcf": "3x3"}, acne_rate=0.5),
            record(scene="b", technique="shadow_map", params={"slope_bias": 1.0}, acne_rate=0.02),
            record(scene="b", technique="shadow_map", params={"slope_bias": 2.0}, acne_rate=0.9),
            record(scene="b", technique="shadow_volume", params={"slope_bias": 1.0}, acne_rate=0.9),
            record(scene="c", technique="shadow_map", params={}, acne_rate=0.9)]
    (r,) = evaluate(recs, [th(technique="shadow_map", params={"slope_bias": 1.0}, mean=0.3)])
    assert r["records"] == 2 and r["value"] == pytest.approx(0.26)  # int 1 == 1.0
    assert r["params"] == {"slope_bias": 1.0}
    rs = evaluate(recs, [th(scene="b", technique="*", params={"slope_bias": 1.0}, max=1)])
    assert [(x["scene"], x["technique"]) for x in rs] == [("b", "shadow_map"), ("b", "shadow_volume")]
    rs = evaluate(recs, [th(scene="b", technique="shadow_map", max=1)])
    assert [x["params"] for x in rs] == [{"slope_bias": 1.0}, {"slope_bias": 2.0}]
    (r,) = evaluate(recs, [th(params={"pcf": "3x3"}, max=1)])
    assert r["scene"] == "a"
    # a string never equals a number, a bool never equals 1
    with pytest.raises(CheckError, match="matches no record"):
        evaluate(recs, [th(params={"slope_bias": "1.0"}, max=1)])
    with pytest.raises(CheckError, match="matches no record"):
        evaluate(recs, [th(params={"slope_bias": True}, max=1)])
    # shading selector
    with pytest.raises(CheckError, match="matches no record"):
        evaluate(recs, [th(shading="lambert", max=1)])
    assert len(evaluate(recs, [th(shading="blinn*", max=1)])) == 5


def test_wildcard_skips_records_without_the_metric():
    recs = [record(scene="hard", acne_rate=0.001), record(scene="soft", penumbra_mae=0.2)]
    (r,) = evaluate(recs, [th(max=0.01)])
    assert r["scene"] == "hard" and r["status"] == "pass"


# ------------------------------------------------------------------ JUnit and exits


def test_junit_counts(tmp_path):
    recs = [record(acne_rate=0.02), record(scene="s2", acne_rate=0.001),
            record(scene="s3", acne_rate=0.5, noisy=("acne_rate",)),
            record(scene="s4", params={"slope_bias": 1.0}, acne_rate=0.003)]
    results = evaluate(recs, [th(max=0.01), th(mean=1.0)])
    out = tmp_path / "junit.xml"
    write_junit(results, out)
    root = ET.parse(out).getroot()
    cases = root.findall(".//testcase")
    assert len(cases) == 5
    assert len(root.findall(".//testcase/failure")) == 1
    assert len(root.findall(".//testcase/skipped")) == 1
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("5", "1", "1")
    names = [(c.get("classname"), c.get("name")) for c in cases]
    assert names == [("box_on_plane.shadow_map", "acne_rate"), ("s2.shadow_map", "acne_rate"),
                     ("s3.shadow_map", "acne_rate"), ("s4.shadow_map", "acne_rate[slope_bias=1.0]"),
                     ("*.*", "acne_rate.mean")]
    failure = cases[0].find("failure")
    assert failure.get("message").startswith("FAIL box_on_plane/shadow_map acne_rate = 0.0200 > max 0.0100")
    assert [p.name for p in tmp_path.iterdir()] == ["junit.xml"]  # no temp file left behind


def test_check_exit_codes_and_lines(tmp_path):
    thresholds = write(tmp_path, "t.toml", GOOD)
    good = [record(technique="shadow_volume", edge_error=0.01),
            record(scene="x", params={"slope_bias": 1.0}, acne_rate=0.005),
            record(scene="y", params={"slope_bias": 1.0}, acne_rate=0.001)]
    code, results = run_check(results_file(tmp_path, good), thresholds)
    lines = format_lines(results)
    assert code == 0
    assert lines[0].startswith("PASS box_on_plane/shadow_volume edge_error = 0.0100 <= max 0.0200 (-50.0 %)")
    assert lines[1].startswith("PASS */shadow_map {slope_bias=1.0} acne_rate mean over 2 records = 0.0030")
    assert lines[-1] == "2 checks: 2 passed, 0 warned, 0 failed, 0 cannot resolve"

    bad = [dict(good[0], metrics={"edge_error": 0.05, "within_noise": {}})] + good[1:]
    junit = tmp_path / "out.xml"
    code, results = run_check(results_file(tmp_path, bad, "bad.json"), thresholds, junit)
    lines = format_lines(results)
    assert code == 1
    assert lines[0] == "FAIL box_on_plane/shadow_volume edge_error = 0.0500 > max 0.0200 (+150.0 %)"
    assert lines[-1] == "2 checks: 1 passed, 0 warned, 1 failed, 0 cannot resolve"
    assert len(ET.parse(junit).getroot().findall(".//failure")) == 1

    code, results = run_check(results_file(tmp_path, bad, "bad.json"), thresholds)
    assert code == 1 and [r["status"] for r in results] == ["fail", "pass"]


def test_check_errors_write_nothing(tmp_path):
    thresholds = write(tmp_path, "t.toml", GOOD)
    junit = tmp_path / "out.xml"
    with pytest.raises(CheckError, match="no such results file"):
        run_check(tmp_path / "missing.json", thresholds, junit)
    no_bias_1 = [record(technique="shadow_volume", edge_error=0.01), record(params={"slope_bias": 2.0}, acne_rate=0.0)]
    with pytest.raises(CheckError, match=r"t\.toml: threshold\[1\]: matches no record"):
        run_check(results_file(tmp_path, no_bias_1), thresholds, junit)
    assert not junit.exists()
    with pytest.raises(CheckError, match="folder does not exist"):
        run_check(results_file(tmp_path, [record(technique="shadow_volume", edge_error=0.01),
                                          record(params={"slope_bias": 1.0}, acne_rate=0.0)]),
                  thresholds, tmp_path / "nope" / "out.xml")


def test_nan_in_limits_never_slips_through():
    with pytest.raises(CheckError, match="must be finite"):
        parse_thresholds({"threshold": [{"scene": "*", "technique": "*", "metric": "m", "max": math.nan}]}, "f")


# ----------------------------------------------------------------- warn / fail levels

LEVELS = """
[[threshold]]
scene = "*"
technique = "*"
metric = "acne_rate"
max = { warn = 0.01, fail = 0.02 }
"""


def test_levels_parse_into_warn_and_fail(tmp_path):
    (t,) = load_thresholds(write(tmp_path, "t.toml", LEVELS))
    assert t.warns == {"max": 0.01} and t.limits == {"max": 0.02} and t.forms() == ["max"]
    (only_warn,) = parse_thresholds({"threshold": [{"scene": "*", "technique": "*", "metric": "m",
                                                    "mean": {"warn": 0.5}}]})
    assert only_warn.warns == {"mean": 0.5} and only_warn.limits == {} and only_warn.forms() == ["mean"]


@pytest.mark.parametrize("value, status", [(0.005, "pass"), (0.01, "pass"), (0.015, "warn"), (0.02, "warn"),
                                           (0.0201, "fail")])
def test_a_value_between_warn_and_fail_warns(tmp_path, value, status):
    (r,) = evaluate([record(acne_rate=value)], load_thresholds(write(tmp_path, "t.toml", LEVELS)))
    assert r["status"] == status and r["warn"] == 0.01 and r["limit"] == 0.02
    assert r["margin_pct"] == pytest.approx((value - 0.02) / 0.02 * 100)
    assert format_result(r).startswith(f"{status.upper()} box_on_plane/shadow_map acne_rate")
    assert "warn 0.0100 / fail 0.0200" in format_result(r)


def test_warns_exit_0_unless_strict(tmp_path):
    results = evaluate([record(acne_rate=0.015)], load_thresholds(write(tmp_path, "t.toml", LEVELS)))
    assert exit_code(results) == 0 and exit_code(results, strict=True) == 1


def test_a_warn_within_noise_passes_and_an_only_warn_level_never_fails(tmp_path):
    ts = load_thresholds(write(tmp_path, "t.toml", LEVELS))
    (noisy,) = evaluate([record(acne_rate=0.015, noisy=("acne_rate",))], ts)
    assert noisy["status"] == "pass" and "within the reference noise" in noisy["detail"]
    warn_only = parse_thresholds({"threshold": [{"scene": "*", "technique": "*", "metric": "acne_rate",
                                                 "max": {"warn": 0.01}}]})
    (r,) = evaluate([record(acne_rate=0.9)], warn_only)
    assert r["status"] == "warn" and r["limit"] is None and exit_code([r]) == 0
    assert r["margin_pct"] == pytest.approx(8900.0)


def test_aggregate_levels(tmp_path):
    ts = parse_thresholds({"threshold": [{"scene": "*", "technique": "*", "metric": "acne_rate",
                                          "mean": {"warn": 0.01, "fail": 0.03}}]})
    recs = [record(acne_rate=0.01), record(scene="stairs", acne_rate=0.03)]
    (r,) = evaluate(recs, ts)
    assert r["status"] == "warn" and r["value"] == pytest.approx(0.02) and r["records"] == 2
    (r,) = evaluate(recs + [record(scene="x", acne_rate=0.2)], ts)
    assert r["status"] == "fail"


def test_fail_percent_tolerates_that_share_of_failing_checks(tmp_path):
    ts = parse_thresholds({"threshold": [{"scene": "*", "technique": "*", "metric": "acne_rate", "max": 0.01}]})
    recs = [record(scene=f"s{i}", acne_rate=0.02 if i < 2 else 0.0) for i in range(10)]
    results = evaluate(recs, ts)
    assert sum(r["status"] == "fail" for r in results) == 2
    assert exit_code(results) == 1
    assert exit_code(results, fail_percent=19.9) == 1  # 1.99 of 10 checks: 1 may fail
    assert exit_code(results, fail_percent=20) == 0
    path = results_file(tmp_path, recs)
    tpath = write(tmp_path, "t.toml", '[[threshold]]\nscene="*"\ntechnique="*"\nmetric="acne_rate"\nmax=0.01\n')
    code, results = run_check(path, tpath, fail_percent=25)
    lines = format_lines(results, fail_percent=25)
    assert code == 0 and lines[-1].endswith("(2 failed: within --fail-percent 25)")
    with pytest.raises(CheckError, match="--fail-percent: must be a number from 0 to 100"):
        run_check(path, tpath, fail_percent=101)


def test_junit_marks_a_warn_in_system_out(tmp_path):
    results = evaluate([record(acne_rate=0.015)], load_thresholds(write(tmp_path, "t.toml", LEVELS)))
    root = ET.parse(write_junit(results, tmp_path / "j.xml")).getroot()
    (case,) = root.iter("testcase")
    assert case.find("failure") is None and case.find("system-out").text.startswith("WARN ")


def test_a_scene_variants_name_matches_itself_though_it_holds_brackets():
    """"area_light[lights.panel.u.0=2]" as an fnmatch pattern is a character class: the
    entry must still match the record of that name, and only it."""
    name = "area_light[lights.panel.u.0&lights.panel.v.2=0.5]"
    recs = [record(scene=name, technique="pcss", penumbra_mae=0.2), record(scene="area_light", technique="pcss",
                                                                        penumbra_mae=0.9)]
    verdicts = evaluate(recs, [th("penumbra_mae", scene=name, technique="pcss", max=0.1)])
    assert [(v["scene"], v["status"]) for v in verdicts] == [(name, "fail")]


def test_make_thresholds_tells_shading_modes_apart(tmp_path):
    """The shading study's records of one scene differ only in shading: each gets entries
    of its own that match it alone, and a technique's means stay over its Phong records."""
    import subprocess
    import sys
    import tomllib
    from pathlib import Path

    recs = []
    for shading, err in (("flat", 0.5), ("gouraud", 0.2), ("phong", 0.01)):
        for scene in ("ball[rings=6]", "ball[rings=12]"):
            r = record(scene=scene, technique="forward", shading=shading, relmse=err, acne_rate=err / 10)
            r.update(params_set={}, counts={"relmse": 1000, "acne_rate": 1000})
            recs.append(r)
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"records": recs, "environment": {"suite": "t", "size": 64, "spp": 8, "seeds": 2,
                                                                 "area_samples": 4}}))
    script = Path(__file__).resolve().parents[2] / "scripts" / "make_thresholds.py"
    out = subprocess.run([sys.executable, str(script), str(path)], capture_output=True, text=True, check=True).stdout
    entries = tomllib.loads(out)["threshold"]
    verdicts = evaluate(recs, parse_thresholds({"threshold": entries}, "generated"))
    assert verdicts and all(v["status"] == "pass" for v in verdicts)
    per_record = [t for t in entries if "max" in t]
    assert len(per_record) == 12 and all(t["shading"] in ("flat", "gouraud", "phong") for t in per_record)
    means = [t for t in entries if "mean" in t]
    assert means and all(t["shading"] == "phong" for t in means)
