"""Web-app panels for proposals, UAV attributes and dataset mode. Only render and forward: the logic is in
:mod:`annotator.proposals`, :mod:`annotator.attributes` and :mod:`annotator.dataset_mode`.

``version`` counters (refreshes done) let tests wait on observable state.
"""

from __future__ import annotations

import traceback

import numpy as np

from dataset.errors import EsuavError

from annotator.attributes import CLASSES, TAGS, attributes_of
from annotator.project_file import safe_child
from annotator.proposals import ACCEPTED, Proposals

NEW_UAV = "new UAV"


class ProposalPanel:
    """The Proposals tab: run the detector (progress, cancel), load a box file, accept / reject, and the
    proposal boxes drawn on the image (:meth:`draw`)."""

    def __init__(self, app, tab, proposals: Proposals | None = None) -> None:
        self.app = app
        self.props = proposals or Proposals(app.ann)
        self.version = 0
        self.last_action = ""  # what the last decision did (tests wait on it)
        g = app.server.gui
        with tab:
            self.status_md = g.add_markdown(self._status())
            self.run = g.add_button_group("detector", ("run detector", "cancel"))
            self.progress = g.add_progress_bar(0.0, animated=False)
            self.box_file = g.add_text("box file", initial_value="",
                                       hint="MOT .txt or FRED coordinates.txt in the project's folder")
            self.btn_boxes = g.add_button("Load box file")
            self.pick = g.add_dropdown("proposal", ("-",), initial_value="-")
            self.into = g.add_dropdown("accept into", (NEW_UAV,), initial_value=NEW_UAV)
            self.act = g.add_button_group("decide", ("accept", "accept all", "reject", "go to"))
            self.list_md = g.add_markdown("")
        self.run.on_click(app._guard(self._on_run))
        self.btn_boxes.on_click(app._guard(self._on_boxes))
        self.act.on_click(app._guard(self._on_act))
        self.props.subscribe(self._on_change)
        self.show()

    # -- actions ---------------------------------------------------------------------------------
    def _on_run(self, event) -> None:
        if self.run.value == "cancel":
            if not self.props.cancel():
                raise EsuavError("the detector is not running")
            return
        self.props.detect()
        self.show()

    def _on_boxes(self, event) -> None:
        folder = (self.app.ann.project_path or self.app.ann.source.recording).resolve().parent
        n = self.props.load_boxes(safe_child(folder, self.box_file.value))
        self.app._say(event, "Proposals", f"{n} loaded from {self.box_file.value}")

    def selected(self) -> int:
        v = self.pick.value
        if v == "-":
            raise EsuavError("choose a proposal first")
        return int(v.split()[1])

    def _on_act(self, event) -> None:
        v = self.act.value
        if v == "accept all":
            ids = self.props.accept_all()
            self.app._say(event, "Accepted", f"{len(ids)} proposals, one new UAV each")
            self.last_action = f"accepted all -> trackers {ids}"
        elif v == "accept":
            into = None if self.into.value == NEW_UAV else int(self.into.value.split()[-1])
            pid = self.selected()
            (tid,) = self.props.accept(pid, target=into)
            self.app.selected = tid
            self.app._say(event, "Accepted", f"proposal {pid} -> tracker {tid}")
            self.goto(pid)
            self.last_action = f"accepted {pid} -> tracker {tid}"
        elif v == "reject":
            pid = self.selected()
            self.props.reject(pid)
            self.last_action = f"rejected {pid}"
        else:
            self.goto(self.selected())
        self.app._refresh_lists()
        self.app.request_render()

    def goto(self, pid: int) -> None:
        """Shows the proposal's first row: the view time there."""
        p = self.props.get(pid)
        app = self.app
        ms = int(round((p.t_first - app.t0) / 1000 - float(app.window.value) / 2))
        app.t_slider.value = int(min(max(ms, 0), app.duration_ms))

    # -- view ------------------------------------------------------------------------------------
    def _on_change(self, what: str) -> None:
        try:
            job = self.props.jobs.current
            if job is not None:
                self.progress.value = float(100.0 * job.progress)
            if what == "progress":
                return
            if what == "job" and job is not None and job.state == "failed":
                self.app._say(None, "Detector failed", self.props.message, color="red")
            self.show()
            self.app.review._redraw_timeline()
            self.app.request_render()
        except Exception:
            traceback.print_exc()

    def _status(self) -> str:
        p = self.props
        job = p.jobs.current
        state = "" if job is None else f" · detector: {job.state}"
        n_open = len(p.open())
        return f"**proposals**: {len(p.items)} ({n_open} open){state}  \n{p.message}"

    def show(self) -> None:
        p = self.props
        self.status_md.content = self._status()
        opts = [f"proposal {q.id}" for q in p.open()]
        self.pick.options = ("-", *opts) if opts else ("-",)
        if opts and self.pick.value == "-":
            self.pick.value = opts[0]
        self.into.options = (NEW_UAV, *[f"UAV {k}" for k in self.app.ann.spec.target_ids()])
        t0 = self.app.t0
        rows = ["| proposal | span (ms) | rows | score | state |", "|---|---|---|---|---|"]
        for q in p.visible()[:30]:
            st = q.state if q.state != ACCEPTED else f"UAV {q.uav}"
            rows.append(f"| {q.id} | {(q.t_first - t0) / 1e3:.0f}–{(q.t_last - t0) / 1e3:.0f} | {q.t_us.size} | "
                        f"{float(np.mean(q.score)):.2f} | {st} |")
        self.list_md.content = "\n".join(rows) if len(rows) > 2 else ""
        self.version += 1

    def draw(self, img: np.ndarray, t_us: int, window_us: int) -> None:
        """Proposal boxes (open: light grey, accepted: their UAV's colour) and ids onto the index image."""
        import cv2

        from annotator.indexed import I_ON, uav_index

        vp = self.app.viewport.clamp(self.app.W, self.app.H)
        for q, j in self.props.boxes_at(t_us, window_us):
            col = I_ON if q.uav is None else uav_index(q.uav)
            u0, v0 = vp.to_image(q.x0[j], q.y0[j])
            u1, v1 = vp.to_image(q.x1[j], q.y1[j])
            a = (int(round(float(u0))), int(round(float(v0))))
            b = (int(round(float(u1))), int(round(float(v1))))
            cv2.rectangle(img, a, b, col, 1, cv2.LINE_8)
            cv2.putText(img, f"P{q.id}", (a[0], max(10, a[1] - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, col, 1,
                        cv2.LINE_8)


class AttributesPanel:
    """UAV attributes on the Annotate tab: class and motion tags of the chosen UAV."""

    def __init__(self, app) -> None:
        self.app = app
        g = app.server.gui
        with g.add_folder("UAV attributes", expand_by_default=False):
            self.uav = g.add_dropdown("UAV", ("-",), initial_value="-")
            self.cls = g.add_dropdown("class", CLASSES, initial_value="drone")
            self.tags = {t: g.add_checkbox(t, initial_value=False) for t in TAGS}
            self.btn = g.add_button("Set attributes")
        self.uav.on_update(app._guard(self._on_uav))
        self.btn.on_click(app._guard(self._on_set))

    def refresh(self) -> None:
        uavs = [f"UAV {k}" for k in self.app.ann.spec.target_ids()]
        self.uav.options = ("-", *uavs)

    def _on_uav(self, event) -> None:
        if self.uav.value == "-":
            return
        cls, tags = attributes_of(self.app.ann.uavs, int(self.uav.value.split()[-1]))
        self.cls.value = cls
        for t, cb in self.tags.items():
            cb.value = t in tags

    def _on_set(self, event) -> None:
        if self.uav.value == "-":
            raise EsuavError("choose a UAV first")
        k = int(self.uav.value.split()[-1])
        self.app.ann.set_uav_attributes(k, cls=self.cls.value, tags=[t for t, cb in self.tags.items() if cb.value])
        self.app._say(event, "Attributes", f"UAV {k}: {self.cls.value}")


class DatasetPanel:
    """The Dataset tab (dataset mode): the sequences with their status, open, previous / next, export."""

    def __init__(self, app, tab, browser) -> None:
        self.app = app
        self.browser = browser
        g = app.server.gui
        with tab:
            self.list_md = g.add_markdown("")
            self.pick = g.add_dropdown("sequence", ("-",), initial_value="-")
            self.nav = g.add_button_group("recording", ("◀ previous", "open", "next ▶"))
            self.btn_export = g.add_button("Export to the sequence (labels.h5, meta.json)",
                                           icon=app_icon("DOWNLOAD"))
            self.export_md = g.add_markdown("")
        self.nav.on_click(app._guard(self._on_nav))
        self.btn_export.on_click(app._guard(self._on_export))
        self.show()

    def show(self) -> None:
        self.list_md.content = dataset_table(self.browser.session.entries, self.browser.session.current)
        names = [e.name for e in self.browser.session.entries if e.openable]
        self.pick.options = ("-", *names) if names else ("-",)
        cur = self.browser.session.current
        self.pick.value = cur if cur in names else (names[0] if names else "-")

    def _on_nav(self, event) -> None:
        v = self.nav.value
        if v == "open":
            if self.pick.value == "-":
                raise EsuavError("no sequence can be opened")
            self.browser.open(self.pick.value)
        else:
            self.browser.step(+1 if v.startswith("next") else -1)

    def _on_export(self, event) -> None:
        res = self.browser.export()
        self.export_md.content = (f"wrote `{res['labels'].name}` ({res['n_labelled']:,} labelled events, "
                                  f"{res['n_uavs']} UAV(s)) and `meta.json`")
        self.app._say(event, "Exported", f"{self.browser.session.current}: labels.h5, meta.json")
        self.show()


def app_icon(name: str):
    import viser

    return getattr(viser.Icon, name)


def dataset_table(entries, current: str | None) -> str:
    """The markdown list of a dataset's sequences."""
    rows = ["| sequence | status | UAVs | labelled events | problem |", "|---|---|---|---|---|"]
    for e in entries:
        mark = " ◀" if e.name == current else ""
        lab = "–" if e.n_labelled is None else f"{e.n_labelled:,}"
        rows.append(f"| {e.name}{mark} | {e.status} | {e.n_uavs} | {lab} | {e.problem or ''} |")
    return "\n".join(rows)
