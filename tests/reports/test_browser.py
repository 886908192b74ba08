"""The report in a real browser (issue 7): headless Chromium opens index.html from disk
(no server), every <img> decodes, every inline SVG plot lays out, the summary table has
one row per record, the stress section's ✓/✗ cells are coloured, and a full-page
screenshot is not blank.

Chromium is driven over the DevTools protocol on a pipe (`--remote-debugging-pipe`:
the browser reads JSON messages, each ended by a NUL byte, from fd 3 and writes its
replies and events to fd 4 — https://chromedevtools.github.io/devtools-protocol/ and
Chromium's content/browser/devtools/devtools_pipe_handler.cc), so the test needs no
websocket client and no new dependency. Skipped only when no Chromium binary is on PATH.
"""
from __future__ import annotations

import base64
import fcntl
import io
import json
import os
import select
import shutil
import subprocess
import time

import numpy as np
import pytest
from PIL import Image

from harness.metrics import boundary_band
from reports import SceneImages, TechniqueImages, record_key, write_report

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
TIMEOUT_S = 90.0   # whole browser session; a 2-core CI box under load is slow to start Chromium


def _browser() -> str | None:
    return next((p for p in map(shutil.which, BROWSERS) if p), None)


class DevTools:
    """A headless Chromium and its DevTools pipe. `call(method, params, session)`
    sends one command and returns its result; events are kept in `events`."""

    def __init__(self, binary: str, profile, log):
        to_child_r, self._w = os.pipe()
        self._r, from_child_w = os.pipe()
        # Move the child's ends above fd 10 so the dup2 onto 3 and 4 cannot clobber them.
        hi_r = fcntl.fcntl(to_child_r, fcntl.F_DUPFD_CLOEXEC, 10)
        hi_w = fcntl.fcntl(from_child_w, fcntl.F_DUPFD_CLOEXEC, 10)
        os.close(to_child_r)
        os.close(from_child_w)

        def child_fds():   # dup2 clears close-on-exec: Chromium inherits exactly fds 3 and 4
            os.dup2(hi_r, 3)
            os.dup2(hi_w, 4)

        args = [binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--remote-debugging-pipe",
                f"--user-data-dir={profile}", "--no-first-run", "--no-default-browser-check",
                "--disable-extensions", "--disable-background-networking", "--hide-scrollbars",
                "--mute-audio", "about:blank"]
        self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                     close_fds=False, preexec_fn=child_fds)
        os.close(hi_r)
        os.close(hi_w)
        self.deadline = time.monotonic() + TIMEOUT_S
        self.events: list[dict] = []
        self._buf = b""
        self._next = 0

    def _read_message(self) -> dict:
        while b"\0" not in self._buf:
            left = self.deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("Chromium did not answer in time")
            ready, _, _ = select.select([self._r], [], [], left)
            if ready:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"Chromium closed the pipe (exit code {self.proc.poll()})")
                self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._next += 1
        msg = {"id": self._next, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._read_message()
            if reply.get("id") == self._next:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_event(self, method: str, session: str) -> dict:
        while True:
            for i, e in enumerate(self.events):
                if e.get("method") == method and e.get("sessionId") == session:
                    return self.events.pop(i)
            self.events.append(self._read_message())

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                try:
                    self.call("Browser.close")
                except Exception:
                    pass
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=10)
        finally:
            os.close(self._r)
            os.close(self._w)


#: Run in the page after its load event (which waits for every <img>): what the test checks.
PROBE = """(() => {
  const cells = r => [...r.cells].map(c => c.textContent.trim());
  const families = [...document.querySelectorAll('table.family')];
  const overview = [...document.querySelectorAll('table.overview td')];
  const box = document.querySelector('table.overview').getBoundingClientRect();
  const closed = {width: document.documentElement.scrollWidth, height: document.documentElement.scrollHeight,
                  overview_bottom: box.bottom, viewport: [window.innerWidth, window.innerHeight],
                  cells: overview.length, skipped: overview.filter(c => c.classList.contains('skip')).length,
                  linked: overview.filter(c => c.querySelector('a[href^="#"]')).length,
                  targets: overview.map(c => c.querySelector('a')).filter(a => a)
                                   .every(a => document.getElementById(a.getAttribute('href').slice(1)))};
  document.querySelectorAll('details').forEach(d => { d.open = true; });
  const stress = [...document.querySelectorAll('table.stress td.holds, table.stress td.broken')];
  return {
    title: document.title, closed: closed,
    images: [...document.images].map(i => ({src: i.getAttribute('src'), complete: i.complete,
                                            w: i.naturalWidth, h: i.naturalHeight})),
    svgs: [...document.querySelectorAll('.plot svg')].map(s => {
      const b = s.getBoundingClientRect(); return [b.width, b.height]; }),
    head: cells(families[0].tHead.rows[0]),
    rows: families.flatMap(t => [...t.tBodies[0].rows].map(cells)),
    stress: stress.map(c => ({text: c.textContent.trim(), cls: c.className,
                              bg: getComputedStyle(c).backgroundColor})),
    width: document.documentElement.scrollWidth,
    height: document.documentElement.scrollHeight,
  };
})()"""


def open_report(binary: str, index, tmp_path) -> tuple[dict, bytes]:
    """Load `index` (a path) in headless Chromium: (PROBE's result, full-page PNG bytes)."""
    with open(tmp_path / "chromium.log", "wb") as log:
        dt = DevTools(binary, tmp_path / "profile", log)
        try:
            target = dt.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            session = dt.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            dt.call("Page.enable", session=session)
            dt.call("Emulation.setDeviceMetricsOverride",
                    {"width": 1280, "height": 900, "deviceScaleFactor": 1, "mobile": False}, session)
            dt.call("Page.navigate", {"url": index.resolve().as_uri()}, session)
            dt.wait_event("Page.loadEventFired", session)
            probe = dt.call("Runtime.evaluate", {"expression": PROBE, "returnByValue": True}, session)
            if "exceptionDetails" in probe:
                raise RuntimeError(f"probe failed: {probe['exceptionDetails']}")
            size = dt.call("Page.getLayoutMetrics", session=session)["cssContentSize"]
            shot = dt.call("Page.captureScreenshot", {
                "format": "png", "captureBeyondViewport": True,
                "clip": {"x": 0, "y": 0, "width": size["width"], "height": min(size["height"], 16000), "scale": 1}},
                session)
        finally:
            dt.close()
    return probe["result"]["value"], base64.b64decode(shot["data"])


# ----------------------------------------------------------------------------- the report


def _record(scene, technique, params, metrics, t, params_set=None):
    return {"scene": scene, "technique": technique, "params": params,
            "params_set": params if params_set is None else params_set, "shading": "phong",
            "metrics": {**metrics, "within_noise": {}}, "time_s": {"total": t}, "passes": [],
            "reference": {"variant": "llvm_ad_rgb", "spp": 8}}


def _synthetic(rng):
    """Records of three scenes (a bias sweep, a samples sweep, cube vs sphere maps),
    their images (16×16) and stress records."""
    recs = []
    hard = "grazing<light>"
    for i, sb in enumerate((0.0, 0.5, 2.0)):
        recs.append(_record(hard, "shadow_map", {"bias": 0.0, "slope_bias": sb},
                            {"relmse": 0.1 / (i + 1), "acne_rate": 0.4 / (i + 1), "leak_rate": 0.01 * i}, 0.01))
    recs.append(_record(hard, "shadow_volume", {}, {"relmse": 0.01, "acne_rate": 0.0, "leak_rate": 0.0}, 0.02))
    for n in (1, 4, 16):
        recs.append(_record("area_light", "multi_light", {"samples": n},
                            {"relmse": 0.2 / n, "penumbra_rmse": 0.3 / np.sqrt(n)}, 0.002 * n))
    for k, tech in enumerate(("cubemap", "spheremap")):
        for res in (32, 64, 128):
            recs.append(_record("env_mirrors", tech, {"resolution": res},
                                {"relmse": 0.05, "env_rmse": (8.0 + 4 * k) / res, "env_de2000_mean": (64.0 + k) / res},
                                0.001 * res))
    scenes = {}
    for name in dict.fromkeys(r["scene"] for r in recs):
        ref = rng.random((16, 16, 3), dtype=np.float32)
        vis = (np.arange(16) >= 8).astype(np.float32)[None, :].repeat(16, 0)
        band = boundary_band(vis > 0.5)  # the band the harness passes (reports computes none)
        techs = {record_key(r): TechniqueImages(image=np.clip(ref + rng.normal(0, 0.05, ref.shape), 0, 1),
                                                shadow=vis, visibility=vis, band=band)
                 for r in recs if r["scene"] == name}
        scenes[name] = SceneImages(reference=ref, techniques=techs)
    stress = [{"group": "depth range", "case": "unorm16 <near=1e-3>", "bound": "acne_rate ≤ 0.02", "value": 0.01,
               "limit": 0.02, "holds": True, "numbers": {"texels": 1024}},
              {"group": "depth range", "case": "float32", "bound": "finite", "value": None, "limit": None,
               "holds": False, "numbers": {"why": "NaN"}}]
    return recs, scenes, stress


@pytest.fixture(scope="module")
def browser():
    binary = _browser()
    if binary is None:
        pytest.skip(f"no Chromium on PATH (looked for {', '.join(BROWSERS)})")
    return binary


def test_report_in_headless_chromium(browser, tmp_path):
    recs, scenes, stress = _synthetic(np.random.default_rng(11))
    have = {(r["scene"], r["technique"]) for r in recs}
    skipped = [{"scene": s, "technique": t, "skipped": f"the scene has none of: what {t} needs"}
               for s in scenes for t in dict.fromkeys(r["technique"] for r in recs) if (s, t) not in have]
    index = write_report(tmp_path / "report", recs, scenes, stress=stress, skipped=skipped)
    page, png = open_report(browser, index, tmp_path)

    assert page["title"] == "penumbra report"
    # every image of the report was fetched from disk and decoded
    assert len(page["images"]) >= 1 + sum(1 + len(s.techniques) * 3 for s in scenes.values())
    broken = [i["src"] for i in page["images"] if not (i["complete"] and i["w"] > 0 and i["h"] > 0)]
    assert not broken, f"images that did not load: {broken}"
    # every plot laid out; the three studies + one Pareto plot per scene at least
    assert len(page["svgs"]) >= 3 + len(scenes)
    assert all(w > 100 and h > 100 for w, h in page["svgs"]), page["svgs"]
    # records by family: one row per record, with the scene and technique cells
    assert page["head"][:3] == ["scene", "technique", "params"]
    assert sorted((r[0], r[1]) for r in page["rows"]) == sorted((r["scene"], r["technique"]) for r in recs)
    # at 1280 px: no horizontal scroll, closed or with every section open; the overview
    # opens in the first screen, every cell that has a record links to something on the page
    closed = page["closed"]
    assert closed["viewport"][0] == 1280 and closed["width"] <= 1280 and page["width"] <= 1280, (closed, page["width"])
    assert closed["overview_bottom"] <= closed["viewport"][1], closed
    techniques = {r["technique"] for r in recs}
    assert closed["cells"] == len(techniques) * len(scenes)
    assert closed["skipped"] == len(skipped) and closed["linked"] == closed["cells"] - closed["skipped"], closed
    assert closed["targets"], closed
    assert closed["height"] < page["height"] / 2  # the sections open collapsed: the page opens short
    # stress: ✓ on green, ✗ on red
    marks = {c["text"]: c for c in page["stress"]}
    assert set(marks) == {"✓", "✗"}

    def rgb(css):
        return tuple(int(v) for v in css[css.index("(") + 1:css.index(")")].split(",")[:3])

    ok, bad = rgb(marks["✓"]["bg"]), rgb(marks["✗"]["bg"])
    assert ok[1] > ok[0] + 10 and bad[0] > bad[1] + 10, (ok, bad)

    # the screenshot: a real PNG of the whole page, not a blank single colour
    shot = tmp_path / "report.png"
    shot.write_bytes(png)
    assert shot.stat().st_size > 20_000
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    assert img.shape[1] >= 1280 and img.shape[0] >= min(page["height"], 16000) - 1
    colours = np.unique(img.reshape(-1, 3)[::7], axis=0)
    assert len(colours) > 100 and img.std() > 10
