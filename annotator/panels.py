"""The Review tab of the web app: the timeline image and the review queue, with their hotkeys.

Only renders and forwards: the problems come from :class:`annotator.review.ReviewQueue`, the lanes and the
jumps from :mod:`annotator.timeline`. The queue is recomputed off the GUI thread after every propagation job;
``version`` counts the refreshes (tests wait on it).
"""

from __future__ import annotations

import threading
import traceback

import numpy as np

from dataset.errors import EsuavError

from annotator import timeline as TL
from annotator.render import Viewport
from annotator.review import ReviewQueue, review_input

REVIEW_ZOOM = 4

# command -> (hotkey, modifier); none is a key viser's camera controls act on (annotator.app.VISER_CAMERA_KEYS)
REVIEW_HOTKEYS: dict[str, tuple[str, str | None]] = {
    "Next problem": ("F", None),
    "Previous problem": ("F", "shift"),
    "Mark problem reviewed": ("V", None),
    "Dismiss problem": ("I", None),
    "Selected tracker: start": ("home", None),
    "Selected tracker: end / loss": ("end", None),
    "Next seed": ("pagedown", None),
    "Previous seed": ("pageup", None),
    "Next event of the UAV": ("U", None),
    "Previous event of the UAV": ("U", "shift"),
}


class ReviewPanel:
    """Builds the Review tab into ``app`` (an :class:`annotator.app.AnnotatorApp`) and keeps it current."""

    def __init__(self, app, tab) -> None:
        self.app = app
        self.ann = app.ann
        self.queue = ReviewQueue(self.ann)
        self.lanes: list[TL.Lane] = []
        self.version = 0  # refreshes done
        self._wanted = threading.Event()
        self._stop = threading.Event()
        g = app.server.gui
        with tab:
            self.status_md = g.add_markdown("_review: propagate to get the review queue_")
            self.timeline = g.add_image(self._draw(), label="timeline", format="png")
            self.nav = g.add_button_group("problems", ("◀ prev", "next ▶", "reviewed", "dismiss"))
            self.current_md = g.add_markdown("")
            self.jump = g.add_button_group("selected tracker", ("start", "end / loss", "◀ seed", "seed ▶"))
            self.list_md = g.add_markdown("")
        # the clickable timeline: a strip of the UAVs' lanes in the 3D scene right under the sensor image
        y_top, y_bot, sw = TL.strip_geometry(app.W, app.H)
        self.strip_clicks = 0
        self.strip = app.server.scene.add_image(
            "/timeline_strip", self._draw_strip(), render_width=sw, render_height=y_bot - y_top, format="png",
            position=(sw / 2, (y_top + y_bot) / 2, 0.0), cast_shadow=False, receive_shadow=False)
        self.strip.on_click(app._guard(self._on_strip_click))
        self.nav.on_click(app._guard(self._on_nav))
        self.jump.on_click(app._guard(self._on_jump))
        actions = {
            "Next problem": lambda e: self.goto_problem(+1),
            "Previous problem": lambda e: self.goto_problem(-1),
            "Mark problem reviewed": lambda e: self.decide("reviewed"),
            "Dismiss problem": lambda e: self.decide("dismissed"),
            "Selected tracker: start": lambda e: self.jump_tracker("start"),
            "Selected tracker: end / loss": lambda e: self.jump_tracker("end"),
            "Next seed": lambda e: self.jump_seed(+1),
            "Previous seed": lambda e: self.jump_seed(-1),
            "Next event of the UAV": lambda e: self.jump_uav(+1),
            "Previous event of the UAV": lambda e: self.jump_uav(-1),
        }
        self.commands = {}
        for label, (key, mod) in REVIEW_HOTKEYS.items():
            h = g.add_command(label, hotkey=key, modifier=mod)
            h.on_trigger(app._guard(actions[label]))
            self.commands[label] = h
        app.t_slider.on_update(lambda e: self._redraw_timeline())
        self.ann.subscribe(self._on_model)
        self._thread = threading.Thread(target=self._loop, name="review", daemon=True)
        self._thread.start()
        self._wanted.set()

    # -- refresh ---------------------------------------------------------------------------------
    def _on_model(self, what: str) -> None:
        job = self.ann.jobs.current
        if what == "job" and job is not None and job.finished.is_set():
            self._wanted.set()
        elif what == "edit":
            self._wanted.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            if not self._wanted.wait(0.2):
                continue
            self._wanted.clear()
            try:
                self.refresh()
            except Exception:
                traceback.print_exc()

    def refresh(self) -> None:
        """Recomputes the queue and the lanes (when the propagation changed) and updates the tab."""
        if self.ann.jobs.busy():
            return  # the job's end triggers another refresh
        self.queue.refresh()
        self.lanes = TL.lanes(review_input(self.ann))
        self._show()
        self.version += 1

    def _show(self) -> None:
        st = self.queue.status()
        done = "review done ✔" if st["done"] and st["total"] else ("no problems found" if not st["total"] else "")
        self.status_md.content = (f"**review**: {st['open']} open · {st['reviewed']} reviewed · "
                                  f"{st['dismissed']} dismissed {done}")
        t0 = self.app.t0
        rows = ["| # | t (ms) | UAV | tracker | reason | score |", "|---|---|---|---|---|---|"]
        for i, p in enumerate(self.queue.open()[:12], 1):
            mark = " ◀" if p == self.queue.current else ""
            rows.append(f"| {i}{mark} | {(p.t_us - t0) / 1e3:.0f} | {p.target} | {p.tracker or '–'} | {p.reason} | "
                        f"{p.score:.2f} |")
        self.list_md.content = "\n".join(rows) if len(rows) > 2 else ""
        p = self.queue.current
        self.current_md.content = "" if p is None else (
            f"**{p.reason}** · UAV {p.target} · tracker {p.tracker or '–'} · {(p.t_us - t0) / 1e3:.1f} ms · "
            f"({p.x:.0f}, {p.y:.0f}) px · score {p.score:.2f}  (F / Shift+F: next / previous, V: reviewed, "
            f"I: dismiss)")
        self._redraw_timeline()

    def _draw(self):
        src = self.ann.source
        return TL.draw(self.lanes, t0_us=src.t_start_us, t1_us=src.t_end_us, cursor_us=self.app.t_us(),
                       problems=self.queue.open() if hasattr(self, "queue") else (), selected=self.app.selected,
                       proposals=self.app.proposals.props.visible() if hasattr(self.app, "proposals") else ())

    def _draw_strip(self):
        src = self.ann.source
        return TL.strip(self.lanes, t0_us=src.t_start_us, t1_us=src.t_end_us, cursor_us=self.app.t_us(),
                        window_us=self.app.window_us(), problems=self.queue.open() if hasattr(self, "queue") else ())

    def _redraw_timeline(self) -> None:
        try:
            self.timeline.image = self._draw()
            if hasattr(self, "strip"):
                self.strip.image = self._draw_strip()
        except Exception:
            traceback.print_exc()

    def strip_time_of_ray(self, origin, direction) -> int | None:
        """The time (us) a click ray points at on the strip (None: it misses the strip)."""
        o, d = np.asarray(origin, float), np.asarray(direction, float)
        if abs(d[2]) < 1e-9 or -o[2] / d[2] <= 0:
            return None
        u, v = (o + (-o[2] / d[2]) * d)[:2]
        y_top, y_bot, sw = TL.strip_geometry(self.app.W, self.app.H)
        if not (0.0 <= u <= sw and y_top - 1.0 <= v <= y_bot + 1.0):
            return None
        src = self.ann.source
        return TL.strip_time(u, width=sw, t0_us=src.t_start_us, t1_us=src.t_end_us)

    def _on_strip_click(self, event) -> None:
        t = self.strip_time_of_ray(event.ray_origin, event.ray_direction)
        if t is not None:
            self.show_time(t)
        self.strip_clicks += 1

    # -- actions ---------------------------------------------------------------------------------
    def _on_nav(self, event) -> None:
        v = self.nav.value
        if v.startswith("◀"):
            self.goto_problem(-1)
        elif v.startswith("next"):
            self.goto_problem(+1)
        elif v == "reviewed":
            self.decide("reviewed")
        else:
            self.decide("dismissed")

    def _on_jump(self, event) -> None:
        v = self.jump.value
        if v == "start":
            self.jump_tracker("start")
        elif v.startswith("end"):
            self.jump_tracker("end")
        else:
            self.jump_seed(-1 if v.startswith("◀") else +1)

    def show_time(self, t_us: int) -> None:
        """Moves the view so that the window holds ``t_us``."""
        app = self.app
        w_ms = float(app.window.value)
        ms = int(round((t_us - app.t0) / 1000 - w_ms / 2))
        app.t_slider.value = int(min(max(ms, 0), app.duration_ms))

    def goto_problem(self, k: int):
        """Jumps to the next / previous open problem: view time, a zoom on its place, its tracker selected."""
        p = self.queue.step(k)
        if p is None:
            raise EsuavError("the review queue is empty (propagate first, or every problem was reviewed)")
        app = self.app
        if p.tracker is not None and p.tracker in {t.id for t in self.ann.spec.trackers}:
            app.selected = p.tracker
        else:
            trk = [t.id for t in self.ann.spec.trackers if t.target == p.target]
            if trk:
                app.selected = trk[-1]
        app.viewport = Viewport(scale=app.scale).centred(p.x, p.y, app.W, app.H, zoom=REVIEW_ZOOM)
        if app.zoom.value != str(REVIEW_ZOOM):
            app.zoom.value = str(REVIEW_ZOOM)
        self.show_time(p.t_us)
        app.seed_for.value = f"UAV {p.target}" if f"UAV {p.target}" in app.seed_for.options else app.seed_for.value
        app._refresh_lists()
        app.request_render()
        self._show()
        return p

    def decide(self, kind: str) -> None:
        p = self.queue.decide(kind)
        self.app._say(None, "Review", f"{p.reason} of UAV {p.target} at {(p.t_us - self.app.t0) / 1e3:.0f} ms: {kind}")
        self.queue.current = None
        self._show()

    def _need_lanes(self) -> None:
        if not self.lanes:
            self.lanes = TL.lanes(review_input(self.ann))

    def jump_tracker(self, which: str) -> None:
        tid = self.app._need_selected()
        self._need_lanes()
        if which == "start":
            t = TL.tracker_start(self.lanes, tid)
        else:
            e = TL.tracker_end(self.lanes, tid)
            if e is None:
                raise EsuavError(f"tracker {tid} neither ends nor is lost in what was propagated")
            t = e[0]
        if t is None:
            raise EsuavError(f"tracker {tid} has not run yet")
        self.show_time(t)

    def jump_seed(self, k: int) -> None:
        self._need_lanes()
        t = TL.next_seed(self.lanes, self.app.t_us() + self.app.window_us() // 2, k)
        if t is None:
            raise EsuavError("no further seed")
        self.show_time(t)

    def jump_uav(self, k: int) -> None:
        tid = self.app._need_selected()
        self._need_lanes()
        uav = self.ann.spec.tracker(tid).target
        t = TL.next_uav_event(self.lanes, uav, self.app.t_us() + self.app.window_us() // 2, k)
        if t is None:
            raise EsuavError(f"no further event of UAV {uav}")
        self.show_time(t)

    def stop(self) -> None:
        self._stop.set()
