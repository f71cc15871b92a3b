"""The UAV layer on the Annotate tab: per-UAV switch and main options, the UAV's automatic blobs (end / delete /
restore), and the second-click gesture that gives a seed its velocity.

Only renders and forwards: the switch and the options go to :meth:`annotator.model.Annotation.set_uav_options`,
the blob edits to ``end_auto_blob`` / ``delete_auto_blob`` / ``restore_auto_blob`` (undoable, stored in the UAV's
``uavs`` entry, :mod:`tracker.uav.edits`), a click in mode :data:`SECOND_CLICK` to ``second_click``. What the
panel shows is computed by the plain functions :func:`layer_state` and :func:`auto_choices` (tested directly).
"""

from __future__ import annotations

from dataclasses import dataclass

from dataset.errors import EsuavError
from tracker.uav.edits import auto_direction

SECOND_CLICK = "velocity of selected (2nd click)"

# command -> (hotkey, modifier); not a key viser's camera controls act on (annotator.app.VISER_CAMERA_KEYS)
UAV_HOTKEYS: dict[str, tuple[str, str | None]] = {
    "Velocity of selected at next click": ("G", None),
}


@dataclass(frozen=True)
class LayerState:
    """What the panel shows for one UAV: the switch and the main options (ms, count)."""

    enabled: bool
    max_coast_ms: float
    max_blobs: int


def layer_state(ann, target: int) -> LayerState:
    """The UAV layer options of UAV ``target`` as the project holds them (defaults where it names none)."""
    o = ann.uav_options()[int(target)]
    return LayerState(bool(o.enabled), o.max_coast_us / 1e3, int(o.max_blobs))


@dataclass(frozen=True)
class AutoChoice:
    """One line of the automatic-blob list of a UAV: a blob of the current propagation (``blob_id``) or an edit
    whose blob the propagation no longer shows (a deleted one: ``blob_id`` None)."""

    label: str
    target: int
    direction: int
    spawn_us: int
    blob_id: int | None
    end_us: int | None
    n_events: int


def auto_choices(ann, target: int, t0_us: int = 0) -> list[AutoChoice]:
    """The automatic blobs of UAV ``target`` (``Annotation.auto_rows``) and the edited ones not among them, in
    spawn order; labels give the spawn time in ms from ``t0_us`` and the edit."""
    target = int(target)
    out: list[AutoChoice] = []
    seen = set()
    for r in ann.auto_rows():
        if r.target != target:
            continue
        d = auto_direction(r.id)
        seen.add((d, r.seed_us))
        out.append(AutoChoice("", target, d, r.seed_us, r.id, r.end_us, r.n_events))
    for e in ann.spec.auto_edits_of(target):
        if (e.direction, e.spawn_us) not in seen:
            out.append(AutoChoice("", target, e.direction, e.spawn_us, None, e.end_us, 0))
    out.sort(key=lambda c: (c.spawn_us, c.direction))
    named = []
    for c in out:
        where = "" if c.direction == 1 else " (backward)"
        if c.blob_id is None:
            what = "deleted" if c.end_us == c.spawn_us else f"ended at {(c.end_us - t0_us) / 1e3:.1f} ms"
        else:
            what = f"{c.n_events:,} ev" + ("" if c.end_us is None else f", ends {(c.end_us - t0_us) / 1e3:.1f} ms")
        label = f"spawned {(c.spawn_us - t0_us) / 1e3:.1f} ms{where} · {what}"
        named.append(AutoChoice(label, c.target, c.direction, c.spawn_us, c.blob_id, c.end_us, c.n_events))
    return named


class UavLayerPanel:
    """Builds the "UAV layer" folder into the current tab of ``app`` (an :class:`annotator.app.AnnotatorApp`)."""

    SECOND_CLICK = SECOND_CLICK

    def __init__(self, app) -> None:
        self.app = app
        self.ann = app.ann
        self.version = 0  # refreshes done (tests wait on it)
        g = app.server.gui
        with g.add_folder("UAV layer", expand_by_default=True):
            self.uav = g.add_dropdown("layer of UAV", ("-",), initial_value="-")
            self.enabled = g.add_checkbox("UAV layer on", initial_value=True,
                                          hint="re-acquisition and fragment blobs for this UAV (off: plain trackers)")
            self.max_coast = g.add_number("max coast (ms)", initial_value=200.0, min=0.0, max=60_000.0, step=1.0)
            self.max_blobs = g.add_number("max blobs", initial_value=6, min=1, max=64, step=1)
            self.btn_apply = g.add_button("Apply UAV options")
            self.blob = g.add_dropdown("automatic blob", ("-",), initial_value="-")
            self.blob_do = g.add_button_group("automatic blob edit", ("end here", "delete", "restore"))
            self.blobs_md = g.add_markdown("")
        self.uav.on_update(app._guard(self._on_uav))
        self.enabled.on_update(app._guard(self._on_enabled))
        self.btn_apply.on_click(app._guard(self._on_apply))
        self.blob_do.on_click(app._guard(self._on_blob_edit))
        self._choices: dict[str, AutoChoice] = {}

    # -- refresh ---------------------------------------------------------------------------------
    def target(self) -> int | None:
        v = self.uav.value
        return None if v == "-" else int(v.split()[-1])

    def refresh(self) -> None:
        uavs = [f"UAV {k}" for k in self.ann.spec.target_ids()]
        self.uav.options = ("-", *uavs)
        if self.uav.value == "-" and uavs:
            self.uav.value = uavs[-1]  # the latest UAV (its on_update shows it)
        else:
            self._show()
        self.version += 1

    def _show(self) -> None:
        k = self.target()
        if k is None or k not in self.ann.spec.target_ids():
            self._choices = {}
            self.blob.options = ("-",)
            self.blobs_md.content = ""
            return
        st = layer_state(self.ann, k)
        self.enabled.value = st.enabled  # no-op callback when unchanged (see _on_enabled)
        choices = auto_choices(self.ann, k, self.app.t0)
        self._choices = {c.label: c for c in choices}
        labels = tuple(self._choices) or ("-",)
        keep = self.blob.value if self.blob.value in labels else labels[0]
        self.blob.options = labels
        self.blob.value = keep
        n_auto = sum(1 for c in choices if c.blob_id is not None)
        n_edit = len(self.ann.spec.auto_edits_of(k))
        self.blobs_md.content = (f"UAV {k}: layer **{'on' if st.enabled else 'off'}** · {n_auto} automatic blobs "
                                 f"(dotted on the image) · {n_edit} edited")

    # -- actions ---------------------------------------------------------------------------------
    def _need_target(self) -> int:
        k = self.target()
        if k is None:
            raise EsuavError("seed a UAV first")
        return k

    def _on_uav(self, event) -> None:
        k = self.target()
        if k is not None and k in self.ann.spec.target_ids():
            st = layer_state(self.ann, k)
            self.max_coast.value = st.max_coast_ms
            self.max_blobs.value = st.max_blobs
        self._show()

    def _on_enabled(self, event) -> None:
        k = self.target()
        if k is None or k not in self.ann.spec.target_ids():
            return
        on = bool(self.enabled.value)
        if on == layer_state(self.ann, k).enabled:
            return  # the page shows the model's value: nothing to do
        self.ann.set_uav_options(k, enabled=on)
        self.app._say(event, "UAV layer", f"UAV {k}: {'on' if on else 'off (plain blob trackers)'}")

    def _on_apply(self, event) -> None:
        k = self._need_target()
        self.ann.set_uav_options(k, max_coast_us=int(round(float(self.max_coast.value) * 1000)),
                                 max_blobs=int(self.max_blobs.value))
        self.app._say(event, "UAV layer", f"UAV {k}: max coast {self.max_coast.value} ms, "
                                          f"max blobs {int(self.max_blobs.value)}")

    def chosen(self) -> AutoChoice:
        c = self._choices.get(self.blob.value)
        if c is None:
            raise EsuavError("choose an automatic blob first (propagate to get some)")
        return c

    def _on_blob_edit(self, event) -> None:
        self.blob_edit(self.blob_do.value, event)

    def blob_edit(self, what: str, event=None) -> None:
        """``what``: "end here" (at the view time), "delete" or "restore" for the chosen automatic blob."""
        c = self.chosen()
        if what == "restore":
            self.ann.restore_auto_blob(c.target, c.spawn_us, direction=c.direction)
        elif c.blob_id is None:
            raise EsuavError("that blob is not in the propagation now (restore it, or undo)")
        elif what == "delete":
            self.ann.delete_auto_blob(c.blob_id)
        else:
            self.ann.end_auto_blob(c.blob_id, self.app.t_us())
        self.app._say(event, "Automatic blob", f"{what}: UAV {c.target}, {c.label.split(' · ')[0]}")
        self.app.ann.propagate(until_us=self.app.t_us() + self.app.window_us())

    def second_click(self, x: float, y: float, t_us: int, event=None) -> tuple[float, float]:
        """The selected tracker's seed given again at ``(t_us, x, y)``: its initial velocity (px/s)."""
        tid = self.app._need_selected()
        vx, vy = self.ann.second_click(tid, t_us=t_us, x=x, y=y)
        self.app.click_does.value = "seed"
        self.app._say(event, "Velocity", f"tracker {tid}: ({vx:.0f}, {vy:.0f}) px/s from its seed")
        self.ann.propagate(until_us=self.app.t_us() + self.app.window_us())
        return vx, vy

    def build_commands(self) -> None:
        g = self.app.server.gui
        actions = {"Velocity of selected at next click":
                   lambda e: setattr(self.app.click_does, "value", SECOND_CLICK)}
        self.commands = {}
        for label, (key, mod) in UAV_HOTKEYS.items():
            h = g.add_command(label, hotkey=key, modifier=mod)
            h.on_trigger(self.app._guard(actions[label]))
            self.commands[label] = h
