"""reports: pure helpers (Pareto front, false colour, shadow classes, sRGB PNG) and the
full HTML report on synthetic data."""
from __future__ import annotations

import ast
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import reports
from reports import (SceneImages, TechniqueImages, false_colour, pareto_front, plot_sweep,
                     record_key, shadow_classes, srgb_png, write_report)
from reports import images as im
from reports.plots import error_vs_time

# ----------------------------------------------------------------------------- layering


def test_reports_imports_no_other_penumbra_package():
    forbidden = {"scenes", "rasterizer", "harness"}
    for path in Path(reports.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            else:
                continue
            for n in names:
                assert n.split(".")[0] not in forbidden, f"{path.name} imports {n}"


# ----------------------------------------------------------------------------- pareto


def test_pareto_front_hand_made():
    pts = [(1.0, 5.0),   # 0 front (fastest)
           (2.0, 3.0),   # 1 front
           (3.0, 4.0),   # 2 dominated by 1
           (4.0, 1.0),   # 3 front (most accurate)
           (5.0, 1.0),   # 4 dominated by 3 (equal error, slower)
           (2.0, 3.0),   # 5 duplicate of 1: kept
           (None, 0.0),  # 6 no time: never on the front
           (0.5, float("nan"))]  # 7 NaN error: never on the front
    assert pareto_front(pts) == [0, 1, 5, 3]


def test_pareto_front_edge_cases():
    assert pareto_front([]) == []
    assert pareto_front([(3.0, 3.0)]) == [0]
    # one point dominates all others
    assert pareto_front([(2, 2), (1, 1), (1, 3), (3, 1)]) == [1]
    # same time: only the lowest error survives
    assert pareto_front([(1, 2), (1, 1)]) == [1]


# ----------------------------------------------------------------------------- false colour


def test_false_colour_endpoints_and_clipping():
    lut = im._lut()
    out = false_colour(np.array([[0.0, 2.0, 4.0, 100.0, -1.0, np.inf, np.nan]]), vmax=4.0)
    assert out.dtype == np.uint8 and out.shape == (1, 7, 3)
    assert tuple(out[0, 0]) == tuple(lut[0])       # 0 → first colour
    assert tuple(out[0, 2]) == tuple(lut[-1])      # vmax → last colour
    assert tuple(out[0, 3]) == tuple(lut[-1])      # above vmax clipped
    assert tuple(out[0, 4]) == tuple(lut[0])       # negative clipped to 0
    assert tuple(out[0, 5]) == tuple(lut[-1])      # +inf → last colour
    assert tuple(out[0, 6]) == im.NAN_COLOUR
    assert tuple(out[0, 1]) == tuple(lut[128])     # middle of the map
    # dark at 0, bright at vmax
    assert out[0, 0].astype(int).sum() < 30 and out[0, 2].astype(int).sum() > 500
    with pytest.raises(ValueError):
        false_colour(np.zeros((2, 2)), 0.0)
    with pytest.raises(ValueError):
        false_colour(np.zeros((2, 2)), float("nan"))


def test_false_colour_monotone_in_luminance():
    ramp = np.linspace(0.0, 1.0, 1000)
    rgb = false_colour(ramp, 1.0).astype(np.float64) / 255.0
    lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    y = lin @ im.LUMINANCE_WEIGHTS
    assert np.all(np.diff(y) >= -1e-9), "brighter must mean larger error"
    assert y[-1] > y[0] + 0.5


# ----------------------------------------------------------------------------- sRGB


def test_srgb_png_roundtrip(tmp_path):
    lin = np.zeros((2, 3, 3), np.float32)
    lin[0, 0] = 1.0           # white
    lin[0, 1] = 0.5           # sRGB(0.5) = 0.7354 → 188
    lin[0, 2] = 7.0           # clipped
    lin[1, 0] = -1.0          # clipped to 0
    lin[1, 1] = np.nan        # → black
    lin[1, 2] = 0.001         # linear segment: 12.92 * 0.001 * 255 = 3.29 → 3
    path = srgb_png(tmp_path / "a" / "x.png", lin)
    back = np.asarray(Image.open(path))
    assert back.shape == (2, 3, 3) and back.dtype == np.uint8
    assert back[0, 0].tolist() == [255] * 3
    assert back[0, 1].tolist() == [188] * 3
    assert back[0, 2].tolist() == [255] * 3
    assert back[1, 0].tolist() == [0] * 3
    assert back[1, 1].tolist() == [0] * 3
    assert back[1, 2].tolist() == [3] * 3


# ----------------------------------------------------------------------------- shadow classes


def band_of(visibility, valid=None, **kw) -> np.ndarray:
    """The band a producer passes shadow_classes: harness.metrics' (the test may import
    harness; reports itself must not), of the visibility as the picture reads it."""
    from harness import metrics as M

    lit = np.nan_to_num(np.asarray(visibility, np.float64), nan=0.0) > 0.5
    return M.boundary_band(lit, valid=valid, **kw)


def test_srgb_encode_non_finite_values():
    """+Inf is a value above 1: clipped to white; −Inf clipped to black; NaN (undefined)
    black. harness.images (penumbra render) uses this same encoding."""
    lin = np.array([[np.inf, -np.inf, np.nan, 1.0, 0.0]])
    np.testing.assert_array_equal(im.srgb_encode(lin), [[255, 0, 0, 255, 0]])
    assert "+Inf shown as white" in im.TONE_MAPPING and "NaN as black" in im.TONE_MAPPING


def test_write_png_is_atomic_and_tags_srgb_on_request(tmp_path):
    rgb = np.full((2, 3, 3), 7, np.uint8)
    im.write_png(tmp_path / "a" / "plain.png", rgb)
    im.write_png(tmp_path / "a" / "tagged.png", rgb, srgb_chunk=True)
    with Image.open(tmp_path / "a" / "plain.png") as plain, Image.open(tmp_path / "a" / "tagged.png") as tagged:
        assert "srgb" not in plain.info and tagged.info.get("srgb") == 0
        assert np.array_equal(np.asarray(tagged), rgb)
    assert sorted(f.name for f in (tmp_path / "a").iterdir()) == ["plain.png", "tagged.png"]  # no temp left


def test_write_atomic_keeps_the_old_file_on_failure(tmp_path):
    from reports.files import write_atomic

    target = tmp_path / "index.html"
    target.write_text("old")

    def explode(tmp):
        tmp.write_text("half")
        raise RuntimeError("renderer failed")

    with pytest.raises(RuntimeError, match="renderer failed"):
        write_atomic(target, explode)
    assert target.read_text() == "old" and [f.name for f in tmp_path.iterdir()] == ["index.html"]


@pytest.mark.parametrize("umask", [0o022, 0o077], ids=oct)
def test_report_files_have_the_mode_of_ordinary_new_files(tmp_path, umask):
    import os
    import stat

    from reports.files import write_atomic

    old = os.umask(umask)
    try:
        write_atomic(tmp_path / "index.html", lambda tmp: tmp.write_text("x"))
        im.write_png(tmp_path / "a.png", np.zeros((2, 2, 3), np.uint8))
    finally:
        os.umask(old)
    for name in ("index.html", "a.png"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask


def test_shadow_classes_tiny_case():
    # reference: left half (cols 0..5) shadowed, right half (6..11) lit; band = cols 4..7
    h, w = 4, 12
    vis = np.zeros((h, w), np.float32)
    vis[:, 6:] = 1.0
    shadow = vis.copy()
    shadow[1, 10] = 0.2    # acne: reference lit, technique dark, outside the band
    shadow[2, 1] = 0.9     # leak: reference shadowed, technique lit, outside the band
    shadow[0, 5] = 1.0     # misclassified inside the band: edge error, not a leak
    valid = np.ones((h, w), bool)
    valid[3, 0] = False
    out = shadow_classes(shadow, vis, band_of(vis, valid, band_px=2.0), valid)
    assert out.shape == (h, w, 3) and out.dtype == np.uint8
    colour = lambda i, j: tuple(int(c) for c in out[i, j])
    assert colour(1, 10) == im.ACNE
    assert colour(2, 1) == im.LEAK
    assert colour(0, 5) == im.BAND_WRONG
    assert colour(3, 0) == im.INVALID
    for i in range(h):
        for j in (4, 5, 6, 7):
            if (i, j) != (0, 5):
                assert colour(i, j) == im.BAND, (i, j)
    assert colour(0, 0) == im.SHADOWED and colour(0, 11) == im.LIT
    counts = {c: int((out.reshape(-1, 3) == c).all(axis=1).sum()) for c in (im.ACNE, im.LEAK)}
    assert counts == {im.ACNE: 1, im.LEAK: 1}
    # red is red, blue is blue, band is a neutral grey
    assert im.ACNE[0] > 200 and max(im.ACNE[1:]) < 60
    assert im.LEAK[2] > 200 and im.LEAK[0] < 60
    assert im.BAND[0] == im.BAND[1] == im.BAND[2]


def test_shadow_classes_band_ignores_invalid_changes():
    # the only visibility change is next to an invalid pixel: no band at all
    vis = np.zeros((3, 3))
    vis[1, 1] = 1.0
    valid = np.ones((3, 3), bool)
    valid[1, 1] = False
    band = band_of(vis, valid, band_px=1.5)
    assert not band.any()
    out = shadow_classes(vis.copy(), vis, band, valid)
    assert tuple(out[1, 1]) == im.INVALID
    assert (out.reshape(-1, 3)[[0, 1, 2, 3, 5, 6, 7, 8]] == im.SHADOWED).all()
    with pytest.raises(ValueError):
        shadow_classes(np.zeros((2, 2)), np.zeros((3, 3)), np.zeros((2, 2), bool))
    with pytest.raises(ValueError):
        shadow_classes(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="band is required"):
        shadow_classes(np.zeros((2, 2)), np.zeros((2, 2)), None)


def test_shadow_classes_paint_the_band_they_are_given():
    """The picture draws the band it is given (it computes none): an empty band paints
    no band pixel, a full one nothing but band pixels."""
    vis = np.zeros((4, 6), np.float32)
    vis[:, 3:] = 1.0
    shadow = vis.copy()
    shadow[0, 0] = 1.0  # a leak
    none = shadow_classes(shadow, vis, np.zeros(vis.shape, bool))
    assert not (_painted(none, im.BAND) | _painted(none, im.BAND_WRONG)).any()
    assert _painted(none, im.LEAK).sum() == 1
    full = shadow_classes(shadow, vis, np.ones(vis.shape, bool))
    assert _painted(full, im.BAND).sum() == vis.size - 1 and _painted(full, im.BAND_WRONG).sum() == 1



def _painted(out: np.ndarray, colour) -> np.ndarray:
    return (out == np.asarray(colour, np.uint8)).all(axis=-1)


@pytest.mark.parametrize("seed,band_px", [(0, None), (1, 1.0), (2, 1.5), (3, 2.0), (4, 3.0)])
def test_shadow_classes_paint_exactly_the_pixels_the_hard_metrics_count(seed, band_px):
    """On random inputs (64², seeded: blocky reference visibility with isolated flipped
    pixels, random shadow factors with a few NaN/inf, a random valid mask) the picture
    paints as acne / leak / band-wrong exactly the pixels acne_rate / leak_rate /
    edge_error count as wrong (so their numbers are value·count), and its lit + acne,
    shadowed + leak and band + band-wrong pixels are exactly the pixels each metric counts.
    The band is harness.metrics.boundary_band's, as the harness passes it (band_of).
    None: both sides at their default band."""
    from harness import metrics as M  # the test may import both; reports itself must not

    rng = np.random.default_rng(seed)
    n = 64
    lit = np.kron(rng.random((8, 8)) < 0.5, np.ones((8, 8), bool))
    lit ^= rng.random((n, n)) < 0.02
    shadow = rng.random((n, n))
    shadow[rng.random((n, n)) < 0.01] = np.nan
    shadow[rng.random((n, n)) < 0.005] = np.inf
    valid = rng.random((n, n)) < 0.9
    kw = {} if band_px is None else {"band_px": band_px}
    out = shadow_classes(shadow, lit.astype(np.float32), band_of(lit.astype(np.float32), valid, **kw), valid)
    found = M.hard_shadow_metrics(shadow, lit, valid, **kw)
    acne, leak, edge = found["acne_rate"], found["leak_rate"], found["edge_error"]
    # The band is a proper part of the valid pixels, and every class occurs.
    assert 0 < edge.count < valid.sum()
    for name, colour, metric in (("acne", im.ACNE, acne), ("leak", im.LEAK, leak), ("band", im.BAND_WRONG, edge)):
        painted = _painted(out, colour)
        assert painted.sum() > 0, name
        assert painted.sum() == round(metric.value * metric.count), name
        np.testing.assert_array_equal(painted, metric.error_map > 0, err_msg=name)
    assert (_painted(out, im.LIT) | _painted(out, im.ACNE)).sum() == acne.count
    assert (_painted(out, im.SHADOWED) | _painted(out, im.LEAK)).sum() == leak.count
    assert (_painted(out, im.BAND) | _painted(out, im.BAND_WRONG)).sum() == edge.count
    assert _painted(out, im.INVALID).sum() == (~valid).sum()


# ----------------------------------------------------------------------------- plots


def _rec(scene, technique, params, relmse, t, **extra):
    metrics = {"relmse": relmse, "flip": None if relmse is None else relmse / 2,
               "within_noise": {"relmse": False}}
    metrics.update(extra)
    return {"scene": scene, "technique": technique, "params": params, "shading": "blinn_phong",
            "metrics": metrics, "time_s": {"shadow": t / 2, "total": t},
            "passes": [{"name": "shadow", "status": "ran", "reason": ""}],
            "reference": {"key": f"ref-{scene}", "variant": "llvm_ad_rgb", "spp": 64, "noise_floor": 0.001,
                          "cached": True, "integrator": {"type": "mirror_chains_direct", "max_depth": 2}}}


def test_plot_sweep_svg_is_inline_and_self_contained():
    recs = [_rec("s", t, {"bias": b}, None, 0.01 * (i + 1), acne_rate=0.1 / (i + 1), leak_rate=0.01 * i)
            for t in ("shadow_map", "pcf") for i, b in enumerate((1e-4, 1e-3, 1e-2))]
    svg = plot_sweep(recs, "bias", ["acne_rate", "leak_rate", "time_ms"])
    assert svg.startswith("<svg") and svg.rstrip().endswith("</svg>")
    assert "http" not in svg and "<?xml" not in svg and "DOCTYPE" not in svg
    assert "acne_rate" in svg and "shadow_map" in svg and "pcf" in svg
    assert plot_sweep(recs, "no_such_param", ["acne_rate"]) is None
    # categorical x (cube vs sphere maps by resolution works numerically; map kind is categorical)
    cat = [_rec("s", "env", {"kind": k}, 0.1, 0.01) for k in ("cube", "sphere")]
    assert plot_sweep(cat, "kind", "relmse").startswith("<svg")
    assert error_vs_time([_rec("s", "x", {}, None, 0.1)], "relmse") is None


# ----------------------------------------------------------------------------- the report


class _Parser(HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.hrefs, self.ids, self.tables = [], [], set(), []
        self.svg = 0
        self._stack = []      # open tables: {"class", "rows": [[cell texts]], "section"}
        self._cell = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "img":
            self.imgs.append(a.get("src"))
        if tag == "a" and "href" in a:
            self.hrefs.append(a["href"])
        if tag == "svg":
            self.svg += 1
        if tag == "table":
            self._stack.append({"class": a.get("class"), "head": [], "rows": [], "in_head": False})
        if self._stack:
            t = self._stack[-1]
            if tag == "thead":
                t["in_head"] = True
            elif tag == "tbody":
                t["in_head"] = False
            elif tag == "tr" and not t["in_head"]:
                t["rows"].append([])
            elif tag in ("td", "th"):
                self._cell = {"text": "", "class": a.get("class") or "", "title": a.get("title") or ""}

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._stack and self._cell is not None:
            t = self._stack[-1]
            if t["in_head"]:
                t["head"].append(self._cell["text"].strip())
            elif t["rows"]:
                t["rows"][-1].append({**self._cell, "text": self._cell["text"].strip()})
            self._cell = None
        if tag == "table" and self._stack:
            self.tables.append(self._stack.pop())

    def handle_data(self, data):
        if self._cell is not None:
            self._cell["text"] += data


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    rng = np.random.default_rng(7)
    h, w = 24, 32
    scene_a, scene_b = "hard<shadow>&co", "area_light"
    records = [
        _rec(scene_a, "shadow_map", {"bias": 0.001, "resolution": 512}, 0.05, 0.012,
             acne_rate=0.2, leak_rate=0.0, edge_error=0.3),
        _rec(scene_a, "shadow_volume", {}, 0.002, 0.030, acne_rate=0.0, leak_rate=None, edge_error=0.05),
        _rec(scene_b, "pcss", {"samples": 16}, None, 0.020, penumbra_mae=0.04),
        _rec(scene_b, "multi_light", {"samples": 64}, 0.0004, 0.090, penumbra_mae=0.01),
    ]
    records[1]["metrics"]["within_noise"] = {"relmse": True}
    records[2]["passes"].append({"name": "metrics:environment", "status": "skipped",
                                 "reason": "no reflective <surface>"})
    records[3]["passes"].append({"name": "metrics:hard_shadow", "status": "skipped", "reason": "no point light"})
    scenes = {}
    for name, recs in ((scene_a, records[:2]), (scene_b, records[2:])):
        ref = rng.random((h, w, 3), dtype=np.float32)
        vis = np.zeros((h, w), np.float32)
        vis[:, w // 2:] = 1.0
        if name == scene_b:
            vis[:, w // 2 - 3:w // 2 + 3] = np.linspace(0, 1, 6)
        techs = {}
        for k, r in enumerate(recs):
            shadow = np.clip(vis + rng.normal(0, 0.3, (h, w)), 0, 1).astype(np.float32)
            valid = rng.random((h, w)) > 0.1
            techs[record_key(r)] = TechniqueImages(
                image=(ref + rng.normal(0, 0.05, ref.shape)).astype(np.float32),
                shadow=shadow, visibility=vis, valid=valid,
                flip=rng.random((h, w), dtype=np.float32) if k == 0 else None, band=band_of(vis, valid))
        scenes[name] = SceneImages(reference=ref, techniques=techs)
    thresholds = [
        {"scene": scene_a, "technique": "shadow_map", "metric": "acne_rate", "value": 0.2, "limit": 0.1, "status": "fail"},
        {"scene": scene_a, "technique": "shadow_volume", "metric": "relmse", "value": 0.002, "limit": 0.01, "status": "pass"},
        {"scene": scene_b, "technique": "pcss", "metric": "relmse", "value": None, "limit": 0.01,
         "status": "cannot_resolve"},
    ]
    env = {"variant": "llvm_ad_rgb", "cpu": "<2 cores>", "versions": {"mitsuba": "3.9.1"}}
    out = tmp_path_factory.mktemp("report")
    path = write_report(out, records, scenes, thresholds, env)
    html = path.read_text(encoding="utf-8")
    p = _Parser()
    p.feed(html)
    return {"out": out, "path": path, "html": html, "parser": p, "records": records, "scenes": scenes,
            "thresholds": thresholds, "env": env}


def test_report_plots_drawn_in_worker_processes_give_the_same_page(built, tmp_path):
    """jobs=2 draws the plots in spawned processes while the pictures are written on two
    threads: the page and every picture are byte for byte those of the one-process
    report — also when this process has imported colour-science, which changes numpy's
    print options."""
    import colour  # noqa: F401

    args = (built["records"], built["scenes"], built["thresholds"], built["env"])
    here, there = tmp_path / "one", tmp_path / "two"
    html = write_report(here, *args).read_text(encoding="utf-8")
    assert write_report(there, *args, jobs=2).read_text(encoding="utf-8") == html
    assert html.count("<svg") >= 2  # the page has plots to compare
    ours = sorted(p.relative_to(there) for p in there.rglob("*.png"))
    assert ours and ours == sorted(p.relative_to(here) for p in here.rglob("*.png"))
    assert all((there / p).read_bytes() == (here / p).read_bytes() for p in ours)


def test_drawer_raises_a_plots_error_where_its_result_is_taken():
    from reports.drawing import Drawer

    with Drawer(1) as drawer:
        future = drawer.submit(plot_sweep, [{"technique": "t", "params": {"x": 1}}], "x", None)
        with pytest.raises(TypeError):
            future.result()
        assert drawer.submit(plot_sweep, [], "x", ["relmse"]).result() is None


def test_drawer_writes_pictures_on_its_threads_and_raises_their_errors_where_taken():
    import threading

    from reports.drawing import Drawer

    with Drawer(2) as drawer:
        if drawer.jobs < 2:
            pytest.skip("one CPU: the drawer makes pictures in this thread")
        assert drawer.picture(lambda: threading.current_thread().name).result().startswith("picture")
        future = drawer.picture(np.zeros, -1)
        with pytest.raises(ValueError):
            future.result()
    with Drawer(1) as drawer:
        assert drawer.picture(lambda: threading.current_thread()).result() is threading.current_thread()


def test_report_exists_and_images_resolve(built):
    out, p = built["out"], built["parser"]
    assert built["path"] == out / "index.html" and built["path"].is_file()
    assert p.imgs, "no images in the report"
    for src in p.imgs:
        assert not re.match(r"^[a-z]+:", src), src
        f = out / src
        assert f.is_file(), src
        assert f.resolve().is_relative_to(out.resolve())
        Image.open(f).verify()
    for href in p.hrefs:
        if href.startswith("#"):
            assert href[1:] in p.ids, f"dangling anchor {href}"
        else:
            assert (out / href).is_file(), href
    # reference + per technique: image, abs error; flip only where given; shadow maps
    srcs = set(p.imgs)
    assert sum(s.endswith("/reference.png") for s in srcs) == 2
    assert sum(s.endswith("-abs_error.png") for s in srcs) == 4
    assert sum(s.endswith("-flip.png") for s in srcs) == 2
    assert sum(s.endswith("-shadow_classes.png") for s in srcs) == 4
    assert sum(s.endswith("-shadow_error.png") for s in srcs) == 4   # hard (acne/leak error) and soft
    # the PNG of a technique matches the image's sRGB encoding
    rec = built["records"][0]
    t = built["scenes"][rec["scene"]].techniques[record_key(rec)]
    src = next(s for s in srcs if s.endswith(".png") and "shadow_map" in s and s.count("-") == 0)
    assert np.array_equal(np.asarray(Image.open(out / src)), im.srgb_encode(t.image))


def test_report_summary_one_row_per_record(built):
    """The records tables by scene family: every record in one of them, each with only
    its family's metric columns."""
    p, records = built["parser"], built["records"]
    families = [t for t in p.tables if t["class"] == "records family"]
    assert sum(len(t["rows"]) for t in families) == len(records)
    hard, soft = sorted(families, key=lambda t: "penumbra_mae" in t["head"])
    for t in families:
        assert t["head"][:3] == ["scene", "technique", "params"]
        assert "time (ms)" in t["head"] and "verdict" in t["head"]
    assert "penumbra_mae" not in hard["head"] and "edge_error" in hard["head"] and "penumbra_mae" in soft["head"]
    rows = {(r[0]["text"], r[1]["text"]): (r, t) for t in families for r in t["rows"]}

    def cell(scene, technique, column):
        row, table = rows[(scene, technique)]
        return row[table["head"].index(column)]

    assert cell("hard<shadow>&co", "shadow_map", "time (ms)")["text"] == "12"
    assert cell("hard<shadow>&co", "shadow_map", "acne_rate")["text"] == "0.2"
    assert "fail" in cell("hard<shadow>&co", "shadow_map", "acne_rate")["class"]
    assert cell("hard<shadow>&co", "shadow_map", "verdict")["text"] == "fail"
    assert cell("hard<shadow>&co", "shadow_volume", "leak_rate")["text"] == "—"           # None metric
    assert cell("hard<shadow>&co", "shadow_volume", "relmse")["text"] == "0.002≈"          # within noise, marked
    assert cell("hard<shadow>&co", "shadow_volume", "verdict")["text"] == "pass"
    assert cell("area_light", "pcss", "relmse")["text"] == "—"
    assert "acne_rate" not in soft["head"]                                   # no record of it has one
    assert cell("area_light", "pcss", "verdict")["text"] == "cannot resolve"
    assert cell("area_light", "multi_light", "verdict")["text"] == "—"        # no threshold for this record
    skipped = cell("area_light", "pcss", "skipped")
    assert skipped["text"] == "1" and "no reflective <surface>" in skipped["title"]
    summary = [t for t in p.tables if t["class"] == "records"]
    big = None
    # per-scene tables: two rows each
    per_scene = [t for t in summary if t is not big]
    assert sorted(len(t["rows"]) for t in per_scene) == [2, 2]


def test_report_thresholds_and_skipped_listed(built):
    p = built["parser"]
    th = next(t for t in p.tables if t["class"] == "thresholds")
    assert [r[-1]["text"] for r in th["rows"]] == ["fail", "pass", "cannot resolve"]
    assert [r[-1]["class"].split()[-1] for r in th["rows"]] == ["fail", "pass", "cannot_resolve"]
    assert "1 pass, 0 warn, 1 fail, 1 cannot resolve" in built["html"]
    sk = next(t for t in p.tables if t["class"] == "skipped")
    assert sorted(r[2]["text"] for r in sk["rows"]) == ["metrics:environment", "metrics:hard_shadow"]
    assert "Skipped passes (2)" in built["html"]


def test_report_svg_embedded_and_no_external_urls(built):
    html, p = built["html"], built["parser"]
    assert p.svg >= 2                     # one error-vs-time plot per scene (+ sweeps)
    assert "<svg" in html and "Pareto" in html
    assert not re.search(r"https?://", html), re.search(r".{40}https?://.{40}", html)
    assert "<script" not in html.lower()
    assert not re.search(r"""(src|href)\s*=\s*["']?//""", html)


def test_report_escapes_values(built):
    html = built["html"]
    assert "hard<shadow>&co" not in html and "<shadow>" not in html and "<2 cores>" not in html
    assert "hard&lt;shadow&gt;&amp;co" in html
    assert "&lt;2 cores&gt;" in html
    assert "no reflective &lt;surface&gt;" in html


def test_report_states_tone_mapping_and_environment(built):
    html = built["html"]
    assert "sRGB OETF" in html and "clipped to [0, 1]" in html
    env = next(t for t in built["parser"].tables if t["class"] == "environment")
    assert env["rows"][0][0]["text"] == "variant" and env["rows"][0][1]["text"] == "llvm_ad_rgb"
    assert (built["out"] / "records.json").is_file()


def test_report_without_images_or_thresholds(tmp_path):
    recs = [_rec("s", "a", {"samples": n}, 0.1 / n, 0.001 * n) for n in (1, 4, 16)]
    recs[0]["metrics"]["relmse"] = float("nan")
    path = write_report(tmp_path, recs, {})
    html = path.read_text()
    p = _Parser()
    p.feed(html)
    rows = max((t for t in p.tables if t["class"] == "records family"), key=lambda t: len(t["rows"]))["rows"]
    assert len(rows) == 3 and "verdict" not in html.split("<tbody>")[0]
    assert rows[0][3]["text"] == "—"                    # NaN shown as a dash
    assert p.svg >= 2                                   # error vs time + auto sweep over samples
    assert not re.search(r"https?://", html)


def test_scene_images_validates_shapes():
    ref = np.zeros((4, 5, 3), np.float32)
    with pytest.raises(ValueError):
        SceneImages(reference=np.zeros((4, 5)))
    with pytest.raises(ValueError):
        SceneImages(reference=ref, techniques={"x": TechniqueImages(image=np.zeros((4, 4, 3)))})
    with pytest.raises(ValueError):
        TechniqueImages(image=ref, shadow=np.zeros((5, 4)))
    with pytest.raises(ValueError):
        TechniqueImages(image=ref, band=np.zeros((5, 4)))
    s = SceneImages(reference=ref, techniques={"x": {"image": ref, "valid": np.ones((4, 5))}})
    assert s.techniques["x"].valid.dtype == bool
    with pytest.raises(Exception):
        s.band_px = 3.0                                  # frozen


def test_per_scene_tables_have_as_many_cells_as_headers(tmp_path):
    """Scenes measure different metrics: each scene's table has its own columns, and
    every row has exactly one cell per header."""
    from html.parser import HTMLParser

    from reports import write_report

    records = [
        {"scene": "a", "technique": "t", "params": {}, "metrics": {"acne_rate": 0.1, "relmse": 0.2},
         "time_s": {"total": 0.01}, "passes": []},
        {"scene": "b", "technique": "t", "params": {}, "metrics": {"penumbra_mae": 0.3, "relmse": 0.1},
         "time_s": {"total": 0.02}, "passes": []},
    ]
    index = write_report(tmp_path, records)

    class Tables(HTMLParser):
        def __init__(self):
            super().__init__()
            self.tables, self.row = [], None

        def handle_starttag(self, tag, attrs):
            if tag == "table":
                self.tables.append([])
            elif tag == "tr":
                self.row = 0
            elif tag in ("td", "th") and self.row is not None:
                self.row += int(dict(attrs).get("colspan", 1))

        def handle_endtag(self, tag):
            if tag == "tr" and self.row is not None:
                self.tables[-1].append(self.row)
                self.row = None

    parser = Tables()
    parser.feed(index.read_text())
    for widths in parser.tables:
        assert len(set(widths)) <= 1, widths


# ----------------------------------------------------------------------------- studies (issue 7)

from reports.plots import DEFAULT_STUDIES, set_x_scale, study_series  # noqa: E402


def _full(**given):
    """shadow_map params as a record carries them: every param, defaults filled in."""
    return {"bias": 0.0, "slope_bias": 0.0, "normal_offset": 0.0, "resolution": 1024, **given}


def _study_records():
    recs = []
    # slope_bias sweep (bias 0), bias sweep at slope_bias=1, and the default case
    # (identical to the slope_bias=0 sweep point: kept once per series)
    recs.append(_rec("g", "shadow_map", _full(), 0.1, 0.01, acne_rate=0.5, leak_rate=0.0))
    for i, sb in enumerate((0.0, 0.25, 0.5, 1.0)):
        recs.append(_rec("g", "shadow_map", _full(slope_bias=sb), 0.1, 0.01, acne_rate=0.5 / (i + 1), leak_rate=0.0))
    for i, b in enumerate((0.0, 1e-3, 1e-2)):
        recs.append(_rec("g", "shadow_map", _full(slope_bias=1.0, bias=b), 0.1, 0.01, acne_rate=0.0,
                         leak_rate=0.01 * i))
    for r in recs:
        r["params_set"] = {k: v for k, v in r["params"].items() if v != _full()[k]}
    for n in (1, 4, 16):
        recs.append(_rec("a", "multi_light", {"samples": n, "seed": 0, "area_samples": 16}, 0.1 / n, 0.001 * n,
                         penumbra_rmse=0.3 / n, penumbra_mae=0.25 / n))
        recs.append(_rec("a", "planar_layers", {"layers": n, "spread": 1.0, "area_samples": 16}, 0.1, 0.001 * n,
                         penumbra_rmse=0.2))
    # techniques at one setting: single markers in the soft-shadow comparison (x: their time)
    recs.append(_rec("a", "pcss", {"filter_samples": 32, "area_samples": 16}, 0.1, 0.05, penumbra_mae=0.09))
    recs.append(_rec("a", "soft_shadow_volume", {"mode": "auto", "area_samples": 16}, 0.1, 0.2, penumbra_mae=0.06))
    for n in (1, 2, 4):  # cascades at equal texels
        recs.append(_rec("g", "csm", {"cascades": n, "bias": 0.003, "resolution": 1024}, 0.1, 0.01 * n,
                         edge_error=0.02 / n))
    for spread in (0.5, 1.0, 2.0):
        recs.append(_rec("a", "planar_layers", {"layers": 16, "spread": spread}, 0.1, 0.002, penumbra_rmse=0.2 / spread,
                         umbra_error=0.01 * spread))
    for k, tech in enumerate(("cubemap", "spheremap")):
        for res in (32, 64, 128, 256):
            recs.append(_rec("e", tech, {"resolution": res, "per": "pixel"}, 0.05, 0.001,
                             env_rmse=(1 + k) / res, env_de2000_mean=(10 + k) / res))
    recs.append(_rec("e", "equirect", {"per": "pixel"}, 0.05, 0.001, env_rmse=0.001))
    for k in (1, 3, 5, 7):  # a PCF sweep: the rates stay 0, the mean errors grow
        recs.append(_rec("p", "shadow_map", _full(pcf=k), 0.1, 0.01 * k, acne_rate=0.0, leak_rate=0.0,
                         acne_mae=0.01 * (k - 1), leak_mae=0.001 * k))
    for d in (1, 2, 3):
        recs.append(_rec("m", "mirror", {"depth": d}, 0.2, 0.01 * d, mirror_relmse=0.3 / d))
    # filterable shadow maps against PCF on one scene: widths on one axis (pcf or blur),
    # bytes per texel from the work counters
    for tech, size, params in (("shadow_map", 4, lambda k: _full(pcf=k)), ("vsm", 8, lambda k: {"blur": k}),
                               ("msm", 16, lambda k: {"blur": k}), ("msm", 8, lambda k: {"blur": k, "quantize": True})):
        for k in (1, 3, 9):
            r = _rec("f", tech, params(k), 0.1, 0.01 * k, acne_mae=0.001 * k, leak_mae=0.002 * k * size)
            r["work"] = {"map_texels": 1024 ** 2, "map_bytes": size * 1024 ** 2}
            recs.append(r)
    # scene studies: records of scene variants (scene_base, scene_params), x a scene value
    tess = "objects.ball.rings&objects.ball.segments"
    for rings in (6, 12):
        for shading in ("flat", "gouraud", "phong"):
            r = _variant_rec("b", tess, rings, "forward", 0.1 / rings, relmse_by_object={"ball": 0.05 / rings})
            r.update(shading=shading, work={"triangles": 2 * rings * rings})
            recs.append(r)
    for y in (-1.0, -0.1):
        for kind in ("bias", "slope_bias"):
            recs.append(_variant_rec("z", "lights.sun.direction", [1.0, y, 0.0], "shadow_map", 0.1, params={kind: 1},
                                     acne_mae=-y / 10, leak_mae=0.0, edge_error=0.01))
    for side in (0.5, 3.0):
        for tech in ("multi_light", "pcss", "plateaus"):
            recs.append(_variant_rec("a", "lights.panel.u.0&lights.panel.v.2", side, tech, 0.1, penumbra_mae=side / 10))
    for lift in (0.0, 1.0):
        for tech in ("plateaus", "pcss"):
            recs.append(_variant_rec("h", "objects.bunny.translate.1", lift, tech, 0.1, penumbra_mae=0.1 + lift,
                                     umbra_error=0.01, lit_error=0.01 * lift))
    return recs


def _variant_rec(base, path, value, technique, relmse, params=None, relmse_by_object=None, **metrics):
    r = _rec(f"{base}[{path}={value}]", technique, dict(params or {}), relmse, 0.01, **metrics)
    r.update(scene_base=base, scene_params={path: value}, relmse_by_object=dict(relmse_by_object or {}))
    return r


def test_study_series_groups_by_the_other_params():
    recs = _study_records()
    sb = study_series(recs, ("shadow_map",), "slope_bias")
    # slope_bias varies in one series (bias=0); the bias sweep's records all have slope_bias=1
    assert len(sb) == 1 and sb[0].xs == [0.0, 0.25, 0.5, 1.0] and sb[0].fixed["bias"] == 0.0
    b = study_series(recs, ("shadow_map",), "bias")
    # bias=0 at slope_bias 0, 0.25, 0.5 are single points (no series); at slope_bias=1,
    # bias=0 comes twice (slope_bias sweep's last point, bias sweep's first): kept once
    assert [s.xs for s in b] == [[0.0, 1e-3, 1e-2]] and b[0].fixed["slope_bias"] == 1.0
    env = study_series(recs, ("cubemap", "spheremap", "equirect"), "resolution")
    assert [s.technique for s in env] == ["cubemap", "spheremap"]          # equirect: no resolution


def test_x_scale_symlog_when_zero_is_a_value():
    from matplotlib.figure import Figure
    ax = Figure().subplots()
    assert set_x_scale(ax, [0.0, 1e-3, 3e-3, 1e-2, 3e-2]) == "symlog"
    assert ax.xaxis.get_transform().linthresh == 1e-3
    ax = Figure().subplots()
    assert set_x_scale(ax, [1, 4, 16, 64]) == "log" and ax.xaxis.get_transform().base == 2
    ax = Figure().subplots()
    assert set_x_scale(ax, [0.0, 0.5, 1.0]) == "linear"


def test_report_studies_section(tmp_path):
    recs = _study_records()
    html = write_report(tmp_path, recs).read_text(encoding="utf-8")
    studies = html[html.index('<h2 id="studies">'):html.index("<h2 id=\"scene-")]
    for study in DEFAULT_STUDIES:  # shadow_pcf: scenes p and f (whose PCF sweep the filterable maps meet)
        assert studies.count(f">{study.title} — scene") == (2 if study.key == "shadow_pcf" else 1), study.key
    # each study is drawn for its scene only, with its axes labelled and units stated
    assert 'id="study-shadow_bias-g"' in studies and 'id="study-soft_samples-a"' in studies
    assert 'id="study-soft_spread-a"' in studies and 'id="study-cascades-g"' in studies
    soft = studies[studies.index('id="study-soft_samples-a"'):studies.index('id="study-soft_spread-a"')]
    assert "multi_light" in soft and "planar_layers" in soft  # moving the light and moving the plane, one axis
    assert "soft_shadow_volume" not in soft and "pcss" not in soft  # one setting: no line over samples
    compare = studies[studies.index('id="study-soft_compare-a"'):studies.index('id="study-env_resolution-e"')]
    for name in ("multi_light", "planar_layers", "pcss", "soft_shadow_volume", "total time (ms)"):
        assert name in compare, name  # the sweeps and the single settings, against time
    assert 'id="study-env_resolution-e"' in studies
    assert 'id="study-shadow_pcf-p"' in studies and 'id="study-mirror_depth-m"' in studies
    # the comparison of filterable maps needs two techniques: drawn for "f", not for "p"
    assert 'id="study-filter_width-f"' in studies and 'id="study-filter_width-p"' not in studies
    assert 'id="study-filter_cost-f"' in studies and "stored bytes per shadow-map texel" in studies
    width = studies[studies.index('id="study-filter_width-f"'):studies.index('id="study-filter_cost-f"')]
    for name in ("shadow_map", "vsm", "msm (quantize=True)", "filter width (texels: pcf kernel, or blur box)"):
        assert name in width, name
    pcf = studies[studies.index('id="study-shadow_pcf-p"'):studies.index('id="study-mirror_depth-m"')]
    assert "acne_mae" in pcf and "leak_mae" in pcf and "acne_rate" in pcf
    # each study names the one reference its records were measured against
    assert "reference: ref-p (path depth 2, 64 spp)" in pcf
    assert "reference: ref-m (path depth 2, 64 spp)" in studies and "NOT one reference" not in studies
    for label in ("slope_bias (polygon-offset factor)", "bias (window-depth units)", "acne_rate", "leak_rate",
                  "total time (ms)", "env_rmse (linear radiance)", "cubemap", "spheremap", "penumbra_rmse"):
        assert label in studies, label
    assert "normal_offset (shadow-map texels)" not in studies       # never varied: no empty panel
    assert "slope_bias ∈ {0, 0.25, 0.5, 1}; fixed: bias=0, normal_offset=0" in studies
    assert "bias ∈ {0, 0.001, 0.01}; fixed: normal_offset=0, slope_bias=1" in studies
    # the scene sections link to their studies and do not repeat those sweeps generically
    assert html.count("sweep over slope_bias") == 0 and html.count("sweep over samples") == 0
    assert '<a href="#study-shadow_bias-g">' in html
    assert not re.search(r"https?://", html) and "<script" not in html.lower()


def test_a_study_over_two_references_says_so(tmp_path):
    recs = [r for r in _study_records() if r["scene"] == "m"]
    recs[-1]["reference"] = dict(recs[-1]["reference"], key="other-reference")
    html = write_report(tmp_path, recs).read_text(encoding="utf-8")
    assert "NOT one reference: these records are not comparable" in html


def test_report_without_study_data_has_no_studies_section(tmp_path):
    recs = [_rec("s", "shadow_map", _full(), 0.1, 0.01, acne_rate=0.1)]
    html = write_report(tmp_path, recs).read_text(encoding="utf-8")
    assert 'id="studies"' not in html and "Shadow-map bias" not in html


# ----------------------------------------------------------------------------- stress (issue 8)


def test_report_stress_section(tmp_path):
    stress = [
        {"group": "depth <range>", "case": "unorm16 near=1e-3", "bound": "acne_rate ≤ 0.02", "value": 0.01,
         "limit": 0.02, "holds": True, "numbers": {"texels": 1024, "note": "<b>"}},
        {"group": "depth <range>", "case": "float32", "bound": "finite", "value": None, "limit": None,
         "holds": False, "numbers": {}},
        {"group": "grazing", "case": "85°", "bound": "leak_rate ≤ 0.01", "value": 0.25, "limit": 0.01,
         "holds": False, "numbers": {"x": 1.234567}},
    ]
    html = write_report(tmp_path, [_rec("s", "t", {}, 0.1, 0.01)], stress=stress).read_text(encoding="utf-8")
    assert "Stress: 3 cases, 1 hold, 2 broken" in html
    assert html.index("Stress: 3 cases") < html.index('<h2 id="scene-')          # in the summary
    p = _Parser()
    p.feed(html)
    tables = [t for t in p.tables if t["class"] == "stress"]
    assert len(tables) == 2                                                      # one per group
    assert tables[0]["head"] == ["case", "bound", "value", "limit", "holds", "numbers"]
    rows = tables[0]["rows"] + tables[1]["rows"]
    assert [r[4]["text"] for r in rows] == ["✓", "✗", "✗"]
    assert [r[4]["class"] for r in rows] == ["holds", "broken", "broken"]
    assert rows[1][2]["text"] == "—" and rows[1][3]["text"] == "—"
    assert rows[2][5]["text"] == "x = 1.235"
    assert "&lt;b&gt;" in html and "depth &lt;range&gt;" in html and "<range>" not in html
    assert "Stress" not in write_report(tmp_path / "none", [_rec("s", "t", {}, 0.1, 0.01)]).read_text()


# ----------------------------------------------------------------------------- thresholds from harness.check


def test_threshold_results_of_harness_check_mark_the_right_rows(tmp_path):
    """harness.check's results (per-record `max` with the record's full params, and
    aggregates over a set) land on the right rows, sweep records included."""
    from harness.check import evaluate, parse_thresholds

    recs = _study_records()[:8]            # grazing-light shadow_map records (one is the default case)
    checks = evaluate(recs, parse_thresholds({"threshold": [
        {"scene": "g", "technique": "shadow_map", "metric": "acne_rate", "max": 0.2},
        {"scene": "*", "technique": "shadow_map", "metric": "leak_rate", "mean": 0.001}]}))
    html = write_report(tmp_path, recs, thresholds_result=checks).read_text(encoding="utf-8")
    p = _Parser()
    p.feed(html)
    big = max((t for t in p.tables if t["class"] == "records family"), key=lambda t: len(t["rows"]))
    col = {name: i for i, name in enumerate(big["head"])}
    want = ["fail" if r["metrics"]["acne_rate"] > 0.2 else "pass" for r in recs]
    assert [row[col["acne_rate"]]["class"] for row in big["rows"]] == want
    assert [row[col["verdict"]]["text"] for row in big["rows"]] == want     # the aggregate marks no row
    assert want.count("fail") == 3 and want.count("pass") == 5
    th = next(t for t in p.tables if t["class"] == "thresholds")
    assert len(th["rows"]) == len(recs) + 1
    agg = th["rows"][-1]
    assert [c["text"] for c in agg[:2]] == ["*", "shadow_map"] and agg[4]["text"] == "mean"
    leak = [r["metrics"]["leak_rate"] for r in recs]
    assert sum(leak) / len(leak) > 0.001 and agg[-1]["text"] == "fail"
    assert f"{want.count('pass')} pass, 0 warn, {want.count('fail') + 1} fail" in html


def test_a_metric_at_zero_in_every_series_is_named_once_not_drawn():
    """The PCF records' acne_rate and leak_rate are 0 throughout: the panel says so in its
    title and draws (and lists in the legend) only the metrics that vary."""
    from reports.plots import plot_study

    pcf = next(s for s in DEFAULT_STUDIES if s.key == "shadow_pcf")
    svg = plot_study([r for r in _study_records() if r["scene"] == "p"], pcf)
    assert "(0 throughout: acne_rate, leak_rate)" in svg
    assert "shadow_map: acne_mae" in svg and "shadow_map: leak_mae" in svg
    assert "shadow_map: acne_rate" not in svg and "shadow_map: leak_rate" not in svg
