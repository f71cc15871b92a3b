"""Annotator in headless Chromium: the time from a timeline move to the new frame on the page.

    python benchmarks/annotator_browser.py [--events 10e6] [--rate 2e6] [--moves 40] [--out /tmp/esuav_bench_browser.h5]

Generates (once, cached at --out) the 1280x720 recording of ``benchmarks/annotator.py`` (uniform background plus
three Gaussian drones, --rate events/s), serves it with the annotator's web app and opens it in headless
Chromium (SwiftShader WebGL, viewport 1280x720). Each move is the ``L`` hotkey (next window) pressed in the
page; the page's own clock stamps

* the key press (a capturing ``keydown`` listener),
* the frame decoded: viser's client turns each image message into a blob URL, loads it as a texture and revokes
  the URL in the load callback, right after handing the texture to React; a hook on ``URL.revokeObjectURL``
  matches the blob by its size to the PNG the app sent for that move,
* the frame shown: two animation frames after that (the first runs before the frame that draws the new texture
  is rendered, the second after it).

The server's clock (the same machine's wall clock) stamps the PNG handed to viser. Printed per stage, median
and p95 over the moves: key -> frame sent (websocket in, slider update, render + palette PNG), sent -> decoded
(websocket out + PNG decode + texture), decoded -> shown, and key -> shown, next to the server-side baseline at
the same times: reading the window's events, and rendering + encoding it (the redraw of
``benchmarks/annotator.py``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--disable-quic", "--no-first-run"]

# page-side stamps (ms since the epoch, the page's performance clock)
HOOK = """
(() => {
  const sizes = new Map();
  const rec = {keys: [], shown: []};
  window.__esuav_bench = rec;
  const now = () => performance.timeOrigin + performance.now();
  const create = URL.createObjectURL.bind(URL);
  URL.createObjectURL = (b) => {
    const u = create(b);
    if (b && typeof b.type === "string" && b.type.startsWith("image/")) sizes.set(u, b.size);
    return u;
  };
  const revoke = URL.revokeObjectURL.bind(URL);
  URL.revokeObjectURL = (u) => {
    const n = sizes.get(u);
    if (n !== undefined) {
      sizes.delete(u);
      const r = {size: n, decoded: now(), shown: null};
      rec.shown.push(r);
      requestAnimationFrame(() => requestAnimationFrame(() => { r.shown = now(); }));
    }
    revoke(u);
  };
  window.addEventListener("keydown", () => rec.keys.push(now()), true);
})();
"""


def wait_until(cond, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.002)
    raise RuntimeError(f"timed out waiting for {what}")


def stats(v) -> str:
    v = np.asarray(v, np.float64)
    return f"median {np.median(v):6.1f} ms, p95 {np.percentile(v, 95):6.1f} ms"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--events", type=float, default=10e6)
    ap.add_argument("--rate", type=float, default=2e6, help="events/s of the generated recording")
    ap.add_argument("--moves", type=int, default=40)
    ap.add_argument("--out", default="/tmp/esuav_bench_browser.h5")
    args = ap.parse_args()
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".numba_cache"))
    if not os.path.exists(CHROMIUM):
        print(f"{CHROMIUM} is missing (apt-get install chromium)", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    from benchmarks.annotator import generate
    from dataset.eventfile import EventFile

    path = Path(args.out)
    n_events = int(args.events)
    if not path.exists() or EventFile(path).n_events != n_events:
        generate(path, n_events, args.rate)

    from annotator.app import AnnotatorApp
    from annotator.indexed import encode_png_indexed
    from annotator.model import Annotation

    with tempfile.TemporaryDirectory(prefix="esuav_bench_browser_") as tmp:
        ann = Annotation.open(path, project=Path(tmp) / "bench.esuav.json")
        app = AnnotatorApp(ann, port=0)
        sent: dict[int, float] = {}  # PNG size -> server wall clock (ms) when the PNG was handed to viser
        orig = app.send_indexed

        def send_indexed(idx):
            png = orig(idx)
            sent[len(png)] = time.time() * 1e3
            return png

        app.send_indexed = send_indexed
        src = ann.source
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 720})
                page.add_init_script(HOOK)
                page.goto(app.url)
                wait_until(lambda: len(app.server.get_clients()) > 0 and app.cameras, 60, "the page to connect")
                page.wait_for_selector("canvas")
                app.request_render()
                wait_until(lambda: page.evaluate("window.__esuav_bench.shown.length") > 0, 60, "a first frame")
                n_frames0 = page.evaluate("window.__esuav_bench.shown.length")
                t_view = app.t_us()
                rows = []
                for i in range(args.moves + 3):  # the first 3 warm the path and are not counted
                    f0 = app.frame.version
                    n_keys = page.evaluate("window.__esuav_bench.keys.length")
                    n_shown = page.evaluate("window.__esuav_bench.shown.length")
                    page.keyboard.press("L")
                    wait_until(lambda: app.t_us() > t_view and app.frame.version > f0
                               and app.frame.t_us == app.t_us(), 20, "the frame of the move")
                    t_view = app.t_us()
                    size = len(app.frame.png)
                    rec = wait_until(lambda: page.evaluate(
                        f"(() => {{ const r = window.__esuav_bench.shown.slice({n_shown}).filter("
                        f"s => s.size === {size} && s.shown !== null); return r.length ? r[r.length - 1] : null; }})()"),
                        20, "the frame on the page")
                    key = page.evaluate(f"window.__esuav_bench.keys[{n_keys}]")
                    if i >= 3:
                        rows.append((key, sent.get(size, np.nan), rec["decoded"], rec["shown"], app.render_ms, t_view))
                browser.close()
            r = np.array([row[:5] for row in rows], np.float64)
            key_sent, sent_dec, dec_shown, key_shown = r[:, 1] - r[:, 0], r[:, 2] - r[:, 1], r[:, 3] - r[:, 2], \
                r[:, 3] - r[:, 0]
            times = [row[5] for row in rows]
            read_ms, redraw_ms = [], []
            buf = None
            for t_us in times:  # the baseline at the same times, same process
                t = time.perf_counter()
                ev = src.read(*src.index_range(int(t_us), int(t_us) + app.window_us()))
                read_ms.append((time.perf_counter() - t) * 1e3)
                t = time.perf_counter()
                buf = ann.render_indexed(int(t_us), app.window_us(), out=buf)
                encode_png_indexed(buf)
                redraw_ms.append((time.perf_counter() - t) * 1e3)
            n_win = ev.size
        finally:
            app.stop()
            ann.close()
    print(f"recording: {path} ({n_events / 1e6:.0f} M events, 1280x720, {args.rate / 1e6:.1f} Mev/s; "
          f"{app.window_us() / 1e3:.0f} ms window, ~{n_win / 1e3:.0f} k events); {len(rows)} moves (L hotkey) in "
          f"headless Chromium (SwiftShader), {n_frames0} frame(s) before the first move")
    print(f"  key -> frame sent (server):      {stats(key_sent)}  (of it render + PNG + send: {stats(r[:, 4])})")
    print(f"  sent -> decoded (page):          {stats(sent_dec)}")
    print(f"  decoded -> shown (2 frames):     {stats(dec_shown)}")
    print(f"  key -> shown:                    {stats(key_shown)}")
    print(f"  [baseline, same times: read the window {stats(read_ms)}; render + palette PNG {stats(redraw_ms)}]")
    return 0


if __name__ == "__main__":
    from dataset.errors import run_main

    raise SystemExit(run_main(main))
