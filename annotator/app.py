"""The viser web app: renders an :class:`annotator.model.Annotation` and forwards the browser's input to it.

Nothing here decides anything about the annotation: clicks become ``Annotation`` edits, the view is
``Annotation.render``. All GUI elements are shared (``server.gui``), so every browser tab shows the same
state; each tab keeps its own camera. The image plane lies in z = 0 with 1 world unit = 1 sensor px, row 0
at the top; a click ray is intersected with that plane to get the pixel.
"""

from __future__ import annotations

import itertools
import threading
import time
import traceback
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np
import viser

from dataset.errors import EsuavError

from annotator import access, exports
from annotator.model import WINDOW_MAX_US, WINDOW_MIN_US, Annotation
from annotator.project_file import safe_child
from annotator.render import Viewport, encode_png, uav_colour

NEW_UAV = "new UAV"
SPEEDS = {"0.1x": 0.1, "0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "5x": 5.0}
MAX_CLOUD = 200_000
MAX_DOWNLOAD = 256 << 20


# keys viser's own camera controls act on while held (client CameraControls: WASD/QE move, arrows rotate): a
# plain hotkey on one of them would also tilt or shift the camera, so the image plane would drift off its pose
VISER_CAMERA_KEYS = frozenset("WASDQE") | {"arrowup", "arrowdown", "arrowleft", "arrowright"}

# command -> (hotkey, modifier); none is a plain VISER_CAMERA_KEYS key (tests/test_annotator_ws.py checks)
HOTKEYS: dict[str, tuple[str, str | None]] = {
    "Next window": ("L", None),
    "Previous window": ("J", None),
    "Play / pause": ("space", None),
    "Undo": ("Z", "cmd/ctrl"),
    "Redo": ("Z", "cmd/ctrl+shift"),
    "Redo (Y)": ("Y", "cmd/ctrl"),
    "Propagate forward": ("P", None),
    "Delete selected tracker from here": ("X", None),
    "Delete selected tracker": ("delete", None),
    "Seed a new UAV": ("N", None),
    "Re-seed selected at next click": ("R", None),
    "Cancel propagation": ("escape", None),
}


# the camera every tab starts with (_place_camera): vertical field of view (rad), the canvas aspect it frames
# the image for, and the margin around the image
CAMERA_FOV = 0.9
CAMERA_ASPECT = 16 / 9
CAMERA_MARGIN = 1.08


class CameraPose(NamedTuple):
    """A camera as viser reports it: ``wxyz`` rotates camera to world (OpenCV axes: x right, y down, z
    forward), ``position`` in world units (sensor px), vertical ``fov`` (rad), canvas size (CSS px)."""

    wxyz: tuple[float, float, float, float]
    position: tuple[float, float, float]
    fov: float
    image_width: int
    image_height: int


class Frame(NamedTuple):
    """The latest view handed to viser: ``version`` counts frames sent since start (1 = the first); ``png``
    the bytes sent (empty where viser encodes)."""

    version: int
    t_us: int
    window_us: int
    zoom: int
    x0: int
    y0: int
    png: bytes


def start_pose(width: int, height: int, *, canvas: tuple[int, int] = (1280, 720)) -> CameraPose:
    """The camera each tab gets on connect: looking at the image plane along +z, row 0 at the top."""
    d = max(height / 2 / np.tan(CAMERA_FOV / 2), width / 2 / np.tan(CAMERA_FOV / 2) / CAMERA_ASPECT) * CAMERA_MARGIN
    # camera axes in world coordinates: x right = +x, y down = +y, z forward = +z: the identity rotation
    return CameraPose((1.0, 0.0, 0.0, 0.0), (width / 2, height / 2, -d), CAMERA_FOV, int(canvas[0]), int(canvas[1]))


class AnnotatorApp:
    """Serves one annotation in the browser.

    Args:
        ann: the annotation model.
        host: interface to bind (default loopback only).
        port: TCP port (0: any free one; see :attr:`port`). A port in use is refused
            (:class:`annotator.access.PortTaken`), never replaced by another.
        require_token: ask every request for this launch's token (:attr:`token`, in :attr:`url`); False for a
            trusted machine. Host and Origin are checked either way (``annotator/access.py``).
        allow_hosts: more host names the browser may use to reach the server (a reverse proxy's, say).
        server: serve on this running server instead of starting one (dataset mode: one server, one
            recording after the other; :meth:`stop` then leaves it running). It must have been started by
            :func:`annotator.access.start_server`; ``token`` is then its launch token.
        token: the launch token of ``server`` (ignored without ``server``).
        dataset: the dataset-mode browser (``annotator.dataset_app``): adds the Dataset tab.
        proposals: the proposals of this annotation (default: a fresh ``annotator.proposals.Proposals``).
    """

    def __init__(self, ann: Annotation, *, host: str = "127.0.0.1", port: int = 8080, require_token: bool = True,
                 allow_hosts: Sequence[str] = (), server: viser.ViserServer | None = None, token: str | None = None,
                 dataset=None, proposals=None) -> None:
        self.ann = ann
        self.dataset = dataset
        self._proposals = proposals
        src = ann.source
        self.W, self.H = src.width, src.height
        self.t0 = src.t_start_us
        self.duration_ms = max(1, (src.t_end_us - src.t_start_us) // 1000)
        self._own_server = server is None
        if server is None:
            self.token = access.new_token() if require_token else None
            self.access = access.AccessPolicy(access.host_names(host, allow_hosts), self.token)
            self.server = access.start_server(host=host, port=port, label="ES-UAV annotator", policy=self.access)
        else:
            self.token, self.access, self.server = token, None, server
        self.port = self.server.get_port()
        self.url = access.app_url(host, self.port, self.token)
        self._frames = itertools.count(1)
        self.frame = Frame(0, 0, 0, 1, 0, 0, b"")
        self.cameras: dict[int, CameraPose] = {}  # client id -> the camera that tab last reported
        self.scale = int(min(8, max(1, 1280 // self.W)))  # sharp pixels for small sensors
        self.viewport = Viewport(scale=self.scale)
        self.selected: int | None = None
        self.click_mode = "seed"
        self.render_ms = 0.0
        self._render_wanted = threading.Event()
        self._stop = threading.Event()
        self._playing = False
        self._slider_guard = False
        self._last_save_view = 0.0
        self._build_scene()
        self._build_gui()
        self._build_commands()
        self._build_review()
        ann.subscribe(self._on_model)
        self._render_thread = threading.Thread(target=self._render_loop, name="render", daemon=True)
        self._render_thread.start()
        self._play_thread = threading.Thread(target=self._play_loop, name="play", daemon=True)
        self._play_thread.start()
        self._refresh_lists()
        self.request_render()

    # -- layout ----------------------------------------------------------------------------------
    def _build_scene(self) -> None:
        s = self.server.scene
        s.set_up_direction("-y")
        img = self.ann.render(viewport=Viewport(scale=int(min(8, max(1, 1280 // self.W)))))
        self.image = s.add_image("/frame", img, render_width=self.W, render_height=self.H, format="png",
                                 position=(self.W / 2, self.H / 2, 0.0), cast_shadow=False, receive_shadow=False)
        self.cloud = None
        s.on_click()(self._on_click)
        s.on_click(modifier="shift")(self._on_shift_click)

        @self.server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            client.camera.on_update(self._on_camera)
            if not self._stop.is_set():
                self._place_camera(client)

        for client in self.server.get_clients().values():  # a server already serving (dataset mode)
            client.camera.on_update(self._on_camera)
            self._place_camera(client)

        @self.server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            self.cameras.pop(client.client_id, None)

    def _place_camera(self, client: viser.ClientHandle) -> None:
        pose = start_pose(self.W, self.H)
        with client.atomic():
            client.camera.fov = pose.fov
            client.camera.up_direction = (0.0, -1.0, 0.0)
            client.camera.position = pose.position
            client.camera.look_at = (self.W / 2, self.H / 2, 0.0)

    def _on_camera(self, camera) -> None:
        """Keeps the camera a tab reports (only the browser's own messages call this, not our settings)."""
        self.cameras[camera.client.client_id] = CameraPose(
            tuple(float(v) for v in camera.wxyz), tuple(float(v) for v in camera.position), float(camera.fov),
            int(camera.image_width), int(camera.image_height))

    def screen_of_pixel(self, x: float, y: float, camera: CameraPose | None = None) -> tuple[float, float]:
        """Where sensor pixel ``(x, y)`` (its centre is ``x + 0.5``) shows on a tab's canvas, CSS px from the
        canvas' top-left: the inverse of a click (:meth:`pixel_of_ray`). ``camera``: a tab's pose from
        :attr:`cameras` (default: the pose every tab starts with, :func:`start_pose`)."""
        pose = camera if camera is not None else start_pose(self.W, self.H)
        vp = self.viewport
        p = np.array([(x - vp.x0) * vp.zoom, (y - vp.y0) * vp.zoom, 0.0])  # on the image plane
        rot = viser.transforms.SO3(np.asarray(pose.wxyz, float)).as_matrix()
        pc = rot.T @ (p - np.asarray(pose.position, float))
        if pc[2] <= 0:
            raise ValueError(f"pixel ({x}, {y}) is behind the camera")
        f = pose.image_height / 2 / np.tan(pose.fov / 2)
        return float(pose.image_width / 2 + f * pc[0] / pc[2]), float(pose.image_height / 2 + f * pc[1] / pc[2])

    def _build_gui(self) -> None:
        g = self.server.gui
        g.configure_theme(control_width="large", dark_mode=True, show_share_button=False)
        src = self.ann.source
        self.status = g.add_markdown(self._status_text())
        if self.ann.notices:  # session values the page could not show, clamped when the project was opened
            self.notice_md = g.add_markdown("**Project opened with corrections**: " + "; ".join(self.ann.notices))
        tabs = g.add_tab_group()
        with tabs.add_tab("View", viser.Icon.EYE):
            self.t_slider = g.add_slider("t (ms)", min=0, max=self.duration_ms, step=1,
                                         initial_value=int((self.ann.view_t_us - self.t0) // 1000))
            self.window = g.add_number("window (ms)", initial_value=self.ann.window_us / 1000,
                                       min=WINDOW_MIN_US / 1000, max=WINDOW_MAX_US / 1000,
                                       step=0.1)
            self.playback = g.add_button_group("playback", ("◀ step", "play", "pause", "step ▶"))
            self.speed = g.add_dropdown("speed", tuple(SPEEDS), initial_value="1x")
            self.zoom = g.add_dropdown("zoom", ("1", "2", "4", "8", "16"), initial_value="1",
                                       hint="shift-click the image to centre the zoom")
            self.overlay = g.add_checkbox("trackers on image", initial_value=True)
            self.xyt = g.add_checkbox("x-y-t point cloud", initial_value=False)
            t_s, rate = src.event_rate()
            self.rate_plot = g.add_uplot(
                (t_s, rate / 1e6),
                series=({"label": "t (s)"}, {"label": "Mev/s", "stroke": "#4cc9f0", "width": 1}),
                title="event rate over the recording", aspect=2.2, scales={"x": {"time": False}})
            self.rate_md = g.add_markdown(f"{src.width}x{src.height} px, {src.n_events:,} events, "
                                          f"{self.duration_ms / 1000:.2f} s")
        with tabs.add_tab("Annotate", viser.Icon.PENCIL):
            self.seed_for = g.add_dropdown("click seeds for", (NEW_UAV,), initial_value=NEW_UAV)
            from annotator.uav_panel import SECOND_CLICK

            self.click_does = g.add_dropdown("click does", ("seed", "re-seed selected", "select", SECOND_CLICK),
                                             initial_value="seed")
            self.sel = g.add_dropdown("selected tracker", ("none",), initial_value="none")
            self.btn_delete = g.add_button("Delete tracker", color="red", icon=viser.Icon.TRASH)
            self.btn_delete_from = g.add_button("Delete from here", color="orange", icon=viser.Icon.CUT)
            self.move_to = g.add_dropdown("move selected to", (NEW_UAV,), initial_value=NEW_UAV)
            self.btn_move = g.add_button("Move tracker")
            self.merge_a = g.add_dropdown("merge UAV", ("-",), initial_value="-")
            self.merge_b = g.add_dropdown("into UAV", ("-",), initial_value="-")
            self.btn_merge = g.add_button("Merge UAVs")
            self.undo_redo = g.add_button_group("history", ("undo", "redo"))
            self.trackers_md = g.add_markdown("")
            self.uavs_md = g.add_markdown("")
            from annotator.proposal_panels import AttributesPanel

            self.attributes = AttributesPanel(self)
            from annotator.uav_panel import UavLayerPanel

            self.uav_layer = UavLayerPanel(self)  # per-UAV switch, options, automatic blobs
        with tabs.add_tab("Propagate", viser.Icon.PLAYER_PLAY):
            self.range = g.add_multi_slider("range (ms)", min=0, max=self.duration_ms, step=1,
                                            initial_value=(0, self.duration_ms))
            self.btn_fwd = g.add_button("Propagate forward", icon=viser.Icon.ARROW_RIGHT)
            self.btn_bwd = g.add_button("Propagate backward", icon=viser.Icon.ARROW_LEFT)
            self.btn_cancel = g.add_button("Cancel", color="red", disabled=True)
            self.progress = g.add_progress_bar(0.0, animated=False)
            self.prop_md = g.add_markdown(self._prop_text())
        self._review_tab = tabs.add_tab("Review", viser.Icon.FLAG)
        self._proposals_tab = tabs.add_tab("Proposals", viser.Icon.WAND)
        self._dataset_tab = tabs.add_tab("Dataset", viser.Icon.LIST) if self.dataset is not None else None
        with tabs.add_tab("Export", viser.Icon.DOWNLOAD):
            stem = src.recording.name.split(".")[0] or "annotation"
            self.export_name = g.add_text("file stem", initial_value=stem)
            self.btn_exp_h5 = g.add_button("Labelled event file (.h5)")
            self.btn_exp_npz = g.add_button("EV-UAV .npz")
            self.btn_exp_mot = g.add_button("MOT boxes (.txt, 33.33 ms)")
            self.btn_save = g.add_button("Save project now", icon=viser.Icon.DEVICE_FLOPPY)
            self.export_md = g.add_markdown("")

        self.t_slider.on_update(self._guard(self._on_time))
        self.window.on_update(self._guard(self._on_time))
        self.playback.on_click(self._guard(self._on_playback))
        self.zoom.on_update(self._guard(self._on_zoom))
        self.overlay.on_update(lambda e: self.request_render())
        self.xyt.on_update(lambda e: self.request_render())
        self.sel.on_update(self._guard(self._on_select))
        self.click_does.on_update(self._guard(lambda e: None))
        self.btn_delete.on_click(self._guard(self._on_delete))
        self.btn_delete_from.on_click(self._guard(self._on_delete_from))
        self.btn_move.on_click(self._guard(self._on_move))
        self.btn_merge.on_click(self._guard(self._on_merge))
        self.undo_redo.on_click(self._guard(self._on_history))
        self.btn_fwd.on_click(self._guard(self._on_forward))
        self.btn_bwd.on_click(self._guard(self._on_backward))
        self.btn_cancel.on_click(self._guard(lambda e: self.ann.cancel()))
        self.btn_exp_h5.on_click(self._guard(lambda e: self._export(e, "h5")))
        self.btn_exp_npz.on_click(self._guard(lambda e: self._export(e, "npz")))
        self.btn_exp_mot.on_click(self._guard(lambda e: self._export(e, "mot")))
        self.btn_save.on_click(self._guard(lambda e: (self.ann.save(), self._say(e, "Saved", str(self.ann.project_path)))))

    def _build_commands(self) -> None:
        g = self.server.gui
        actions = {
            "Next window": lambda e: self._step(+1),
            "Previous window": lambda e: self._step(-1),
            "Play / pause": lambda e: self._set_playing(not self._playing),
            "Undo": lambda e: self._on_history(e, "undo"),
            "Redo": lambda e: self._on_history(e, "redo"),
            "Redo (Y)": lambda e: self._on_history(e, "redo"),
            "Propagate forward": self._on_forward,
            "Delete selected tracker from here": self._on_delete_from,
            "Delete selected tracker": self._on_delete,
            "Seed a new UAV": lambda e: setattr(self.seed_for, "value", NEW_UAV),
            "Re-seed selected at next click": lambda e: setattr(self.click_does, "value", "re-seed selected"),
            "Cancel propagation": lambda e: self.ann.cancel(),
        }
        self.commands = {}
        for label, (key, mod) in HOTKEYS.items():
            h = g.add_command(label, hotkey=key, modifier=mod)
            h.on_trigger(self._guard(actions[label]))
            self.commands[label] = h
        self.uav_layer.build_commands()

    def _build_review(self) -> None:
        """The Review tab: timeline and review queue (annotator.panels), with their own hotkeys."""
        from annotator.panels import ReviewPanel

        self.review = ReviewPanel(self, self._review_tab)
        from annotator.proposal_panels import DatasetPanel, ProposalPanel

        self.proposals = ProposalPanel(self, self._proposals_tab, self._proposals)
        self.dataset_panel = DatasetPanel(self, self._dataset_tab, self.dataset) if self.dataset is not None else None

    # -- helpers ---------------------------------------------------------------------------------
    def _guard(self, fn):
        """Runs a callback; an EsuavError (bad input) becomes a red notification in the page."""

        def wrapped(event=None, *args):
            try:
                return fn(event, *args) if args else fn(event)
            except EsuavError as e:
                self._say(event, "Cannot do that", str(e), color="red")
            except Exception as e:  # never let a callback kill the server
                traceback.print_exc()
                self._say(event, "Internal error", f"{e.__class__.__name__}: {e}", color="red")

        return wrapped

    def _say(self, event, title: str, body: str, *, color: str | None = None) -> None:
        self.status.content = f"**{title}**: {body}"
        client = getattr(event, "client", None)
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            try:
                c.add_notification(title, body, auto_close_seconds=4.0, color=color)
            except Exception:
                pass

    def t_us(self) -> int:
        return self.t0 + int(round(self.t_slider.value * 1000))

    def window_us(self) -> int:
        return int(round(float(self.window.value) * 1000))

    def _status_text(self) -> str:
        a = self.ann
        return (f"**{a.source.recording.name}** · {len(a.spec.trackers)} trackers · {len(a.spec.targets)} UAVs · "
                f"project `{a.project_path.name if a.project_path else '(not saved)'}`")

    def _prop_text(self) -> str:
        a = self.ann
        fr, br = a.forward.valid_t_range, a.backward.valid_t_range
        f = "none" if fr is None else f"{(fr[0] - self.t0) / 1e3:.0f} .. {(fr[1] - self.t0) / 1e3:.0f} ms"
        b = "none" if br is None else f"{(br[0] - self.t0) / 1e3:.0f} .. {(br[1] - self.t0) / 1e3:.0f} ms"
        job = a.jobs.current
        state = "" if job is None else f" · last job: {job.state} {job.message}"
        return f"forward done: {f} · backward done: {b}{state}"

    # -- view ------------------------------------------------------------------------------------
    def request_render(self) -> None:
        self._render_wanted.set()

    def _render_loop(self) -> None:
        while not self._stop.is_set():
            if not self._render_wanted.wait(0.2):
                continue
            self._render_wanted.clear()
            try:
                self.render_now()
            except Exception:
                traceback.print_exc()

    def render_now(self) -> np.ndarray:
        """Renders the current view and sends it (the latest request wins; older frames are dropped)."""
        t = time.perf_counter()
        t_us, w_us, vp = self.t_us(), self.window_us(), self.viewport
        img = self.ann.render_indexed(t_us, w_us, viewport=vp, overlay=bool(self.overlay.value),
                                      selected=self.selected, out=getattr(self, "_frame_buf", None))
        if self.overlay.value and hasattr(self, "proposals"):
            self.proposals.draw(img, t_us, w_us)
        self._frame_buf = img
        png = self.send_indexed(img)
        self.frame = Frame(next(self._frames), t_us, w_us, vp.zoom, vp.x0, vp.y0, png)
        if self.xyt.value:
            self._update_cloud(t_us, w_us)
        elif self.cloud is not None:
            self.cloud.visible = False
        self.render_ms = (time.perf_counter() - t) * 1e3
        return img

    def send_image(self, img: np.ndarray) -> bytes:
        """Sends the view as PNG encoded here at the fastest zlib level (viser's own encoder uses level 3);
        returns the PNG sent (empty where viser encodes)."""
        png = encode_png(img, level=1)
        try:
            self.image._data = png
        except AttributeError:  # another viser version: let it encode
            self.image.image = img
            return b""
        return png

    def send_indexed(self, idx: np.ndarray) -> bytes:
        """Sends an index image (annotator.indexed) as a palette PNG: a third of the bytes of RGB to encode;
        returns the PNG sent (empty where viser encodes)."""
        from annotator.indexed import encode_png_indexed, to_rgb

        png = encode_png_indexed(idx)
        try:
            self.image._data = png
        except AttributeError:  # another viser version: let it encode
            self.image.image = to_rgb(idx)
            png = b""
        self.frames_sent = getattr(self, "frames_sent", 0) + 1
        return png

    def _update_cloud(self, t_us: int, w_us: int) -> None:
        ev, tgt, _ = self.ann.window(t_us, w_us)
        n = ev.size
        step = max(1, n // MAX_CLOUD)
        sl = slice(0, n, step)
        depth = 0.5 * self.W
        pts = np.stack([ev.x[sl].astype(np.float32), ev.y[sl].astype(np.float32),
                        ((ev.t[sl] - t_us) / max(1, w_us) * depth + 2.0).astype(np.float32)], axis=1)
        from annotator.render import OFF_RGB, ON_RGB, UAV_PALETTE

        col = np.where(ev.p[sl, None] > 0, np.array(ON_RGB, np.uint8), np.array(OFF_RGB, np.uint8))
        lab = tgt[sl] > 0
        if lab.any():
            col[lab] = UAV_PALETTE[(tgt[sl][lab] - 1) % len(UAV_PALETTE)]
        if pts.shape[0] == 0:
            pts = np.zeros((1, 3), np.float32)
            col = np.zeros((1, 3), np.uint8)
        self.cloud = self.server.scene.add_point_cloud("/cloud", points=pts, colors=col, point_size=1.0,
                                                       point_shape="square", precision="float32")

    def _on_time(self, event) -> None:
        if self._slider_guard:
            return
        self.ann.set_view(self.t_us(), self.window_us())
        now = time.monotonic()
        if now - self._last_save_view > 5.0:  # the view position is part of "resume where I stopped"
            self._last_save_view = now
            self.ann.save()
        self._refresh_lists()
        self.request_render()

    def _step(self, k: int) -> None:
        w_ms = max(1, int(round(float(self.window.value))))
        self.t_slider.value = int(min(max(self.t_slider.value + k * w_ms, 0), self.duration_ms))

    def _on_playback(self, event) -> None:
        v = self.playback.value
        if v == "play":
            self._set_playing(True)
        elif v == "pause":
            self._set_playing(False)
        elif v.startswith("◀"):
            self._step(-1)
        else:
            self._step(+1)

    def _set_playing(self, on: bool) -> None:
        self._playing = bool(on)

    def _play_loop(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            time.sleep(0.05)
            now = time.monotonic()
            dt, last = now - last, now
            if not self._playing:
                continue
            adv = dt * 1000 * SPEEDS.get(self.speed.value, 1.0)
            nv = self.t_slider.value + max(1, int(round(adv)))
            if nv >= self.duration_ms:
                nv, self._playing = self.duration_ms, False
            self.t_slider.value = int(nv)

    def _on_zoom(self, event) -> None:
        z = int(self.zoom.value)
        cx = self.viewport.x0 + self.W / self.viewport.zoom / 2
        cy = self.viewport.y0 + self.H / self.viewport.zoom / 2
        self.viewport = Viewport(scale=self.scale).centred(cx, cy, self.W, self.H, zoom=z)
        self.request_render()

    # -- clicks ----------------------------------------------------------------------------------
    def pixel_of_ray(self, origin, direction) -> tuple[float, float] | None:
        """Sensor pixel where a click ray meets the image plane (None: it misses the plane)."""
        o, d = np.asarray(origin, float), np.asarray(direction, float)
        if abs(d[2]) < 1e-9:
            return None
        s = -o[2] / d[2]
        if s <= 0:
            return None
        u, v = (o + s * d)[:2]
        return self.viewport.to_sensor(float(u), float(v))

    def _on_click(self, event) -> None:
        self._guard(self._click)(event)

    def _click(self, event) -> None:
        o, d = np.asarray(event.ray_origin, float), np.asarray(event.ray_direction, float)
        if abs(d[2]) > 1e-9 and (o + (-o[2] / d[2]) * d)[1] > self.H:
            return  # under the sensor image: the timeline strip, which has its own callback (annotator.panels)
        p = self.pixel_of_ray(event.ray_origin, event.ray_direction)
        if p is None:
            raise EsuavError("the click missed the image")
        x, y = p
        self.handle_pixel_click(x, y, event=event)

    def handle_pixel_click(self, x: float, y: float, *, event=None) -> int | None:
        """What a click at sensor pixel ``(x, y)`` does at the current time (seed / re-seed / select)."""
        # a blob drawn from a window sits where the drone was in the middle of it: seed there
        t = min(self.t_us() + self.window_us() // 2, self.ann.source.t_end_us)
        mode = self.click_does.value
        if mode == "select":
            self._select_nearest(x, y)
            return None
        if mode == self.uav_layer.SECOND_CLICK:  # the selected seed given again: its velocity
            self.uav_layer.second_click(x, y, t, event)
            return None
        if mode == "re-seed selected":
            if self.selected is None:
                raise EsuavError("select a tracker to re-seed first")
            new = self.ann.reseed(self.selected, t_us=t, x=x, y=y)
            self.click_does.value = "seed"
        else:
            target = None if self.seed_for.value == NEW_UAV else int(self.seed_for.value.split()[-1])
            new = self.ann.add_seed(t_us=t, x=x, y=y, target=target)
        self.selected = new
        # live preview: propagate at once to the end of the window shown
        self.ann.propagate(until_us=self.t_us() + self.window_us())
        self._refresh_lists()
        tr = self.ann.spec.tracker(new)
        self.seed_for.value = f"UAV {tr.target}"
        self._say(event, "Seeded", f"tracker {new} of UAV {tr.target} at ({x:.0f}, {y:.0f}) px, "
                                   f"{(t - self.t0) / 1e3:.1f} ms")
        return new

    def _select_nearest(self, x: float, y: float) -> None:
        marks = self.ann.marks(self.t_us(), self.window_us())
        if not marks:
            raise EsuavError("no tracker is visible here")
        m = min(marks, key=lambda m: (m.x - x) ** 2 + (m.y - y) ** 2)
        self.selected = m.id
        self._refresh_lists()
        self.request_render()

    def _on_shift_click(self, event) -> None:
        p = self.pixel_of_ray(event.ray_origin, event.ray_direction)
        if p is None:
            return
        z = int(self.zoom.value) if int(self.zoom.value) > 1 else 4
        self.viewport = Viewport(scale=self.scale).centred(p[0], p[1], self.W, self.H, zoom=z)
        if self.zoom.value != str(z):
            self.zoom.value = str(z)
        self.request_render()

    # -- edits -----------------------------------------------------------------------------------
    def _need_selected(self) -> int:
        if self.selected is None or self.selected not in {t.id for t in self.ann.spec.trackers}:
            raise EsuavError("select a tracker first (list on the Annotate tab, or click mode 'select')")
        return self.selected

    def _on_select(self, event) -> None:
        v = self.sel.value
        self.selected = None if v == "none" else int(v.split()[1])
        self.request_render()

    def _on_delete(self, event) -> None:
        tid = self._need_selected()
        self.ann.delete_tracker(tid)
        self.selected = None
        self._refresh_lists()

    def _on_delete_from(self, event) -> None:
        tid = self._need_selected()
        self.ann.delete_from(tid, self.t_us())
        self._refresh_lists()

    def _on_move(self, event) -> None:
        tid = self._need_selected()
        v = self.move_to.value
        self.ann.move_tracker(tid, None if v == NEW_UAV else int(v.split()[-1]))
        self._refresh_lists()

    def _on_merge(self, event) -> None:
        a, b = self.merge_a.value, self.merge_b.value
        if a == "-" or b == "-":
            raise EsuavError("choose the two UAVs to merge")
        self.ann.merge_uavs(int(b.split()[-1]), int(a.split()[-1]))
        self._refresh_lists()

    def _on_history(self, event, which: str | None = None) -> None:
        which = which or self.undo_redo.value
        what = self.ann.undo() if which == "undo" else self.ann.redo()
        self._refresh_lists()
        self._say(event, "Undone" if which == "undo" else "Redone", what)

    # -- propagation -----------------------------------------------------------------------------
    def _on_forward(self, event) -> None:
        lo, hi = self.range.value
        if not self.ann.spec.trackers:
            raise EsuavError("click on a drone to seed a tracker first")
        job = self.ann.propagate(until_us=self.t0 + int(hi) * 1000)
        self.btn_cancel.disabled = False
        if job.message:
            self._say(event, "Note", job.message)

    def _on_backward(self, event) -> None:
        lo, hi = self.range.value
        if not self.ann.spec.trackers:
            raise EsuavError("click on a drone to seed a tracker first")
        self.ann.propagate(back_to_us=self.t0 + int(lo) * 1000)
        self.btn_cancel.disabled = False

    def _on_model(self, what: str) -> None:
        job = self.ann.jobs.current
        if job is not None:
            self.progress.value = float(100.0 * job.progress)
            self.btn_cancel.disabled = job.finished.is_set()
        if what == "progress":
            self.prop_md.content = self._prop_text()
            self.request_render()
            return
        self.prop_md.content = self._prop_text()
        if what == "job" and job is not None and job.state == "failed":
            self._say(None, "Propagation failed", job.message, color="red")
        self._refresh_lists()
        self.request_render()

    # -- lists -----------------------------------------------------------------------------------
    def _refresh_lists(self) -> None:
        a = self.ann
        spec = a.spec
        uavs = [f"UAV {k}" for k in spec.target_ids()]
        self.seed_for.options = (NEW_UAV, *uavs)
        self.move_to.options = (NEW_UAV, *uavs)
        self.merge_a.options = ("-", *uavs)
        self.merge_b.options = ("-", *uavs)
        ids = [t.id for t in spec.trackers]
        if self.selected not in ids:
            self.selected = None
        self.sel.options = ("none", *[f"tracker {i} (UAV {spec.tracker(i).target})" for i in ids])
        want = "none" if self.selected is None else \
            f"tracker {self.selected} (UAV {spec.tracker(self.selected).target})"
        if self.sel.value != want:
            self.sel.value = want
        rows = a.tracker_rows(self.t_us())
        ms = lambda v: "–" if v is None else f"{(v - self.t0) / 1e3:.0f}"  # noqa: E731
        lines = ["| tracker | UAV | span (ms) | status | events |", "|---|---|---|---|---|"]
        for r in rows:
            mark = " ◀" if r.id == self.selected else ""
            lines.append(f"| {r.id}{mark} | {r.target} | {ms(r.first_us)}–{ms(r.last_us)} | {r.status} | "
                         f"{r.n_events:,} |")
        self.trackers_md.content = "\n".join(lines) if rows else "_no trackers yet: click on a drone's events_"
        ul = ["| UAV | trackers | labelled events | span (ms) |", "|---|---|---|---|"]
        for u in a.uav_rows():
            r, g_, b = uav_colour(u.id)
            ul.append(f"| <span style='color:rgb({r},{g_},{b})'>■</span> {u.name} | {u.n_trackers} | "
                      f"{u.n_labelled:,} | {ms(u.first_us)}–{ms(u.last_us)} |")
        self.uavs_md.content = "\n".join(ul) if spec.targets else ""
        self.attributes.refresh()
        self.uav_layer.refresh()
        if hasattr(self, "proposals"):
            self.proposals.show()
        self.status.content = self._status_text()

    # -- export ----------------------------------------------------------------------------------
    def export(self, kind: str, stem: str | None = None) -> Path:
        """Writes one export into the project's folder; the file name comes from ``stem`` (no paths)."""
        folder = (self.ann.project_path or self.ann.source.recording).resolve().parent
        stem = (stem if stem is not None else self.export_name.value).strip()
        name = {"h5": f"{stem}.labels.h5", "npz": f"{stem}.labels.npz", "mot": f"{stem}.mot.txt"}[kind]
        path = safe_child(folder, name)
        if self.ann.jobs.busy():
            raise EsuavError("a propagation is running: wait for it or cancel it before exporting")
        fn = {"h5": exports.export_event_file, "npz": exports.export_npz, "mot": exports.export_mot}[kind]
        return fn(self.ann, path)

    def _export(self, event, kind: str) -> None:
        path = self.export(kind)
        size = path.stat().st_size
        self.export_md.content = f"wrote `{path}` ({size / 1e6:.2f} MB)"
        client = getattr(event, "client", None)
        if client is not None and size <= MAX_DOWNLOAD:
            client.send_file_download(path.name, path.read_bytes())
        self._say(event, "Exported", f"{path.name} ({size / 1e6:.2f} MB)")

    # -- lifetime --------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()
        self.review.stop()
        if hasattr(self, "proposals"):
            self.proposals.props.close()
        for th in (self._render_thread, self._play_thread, getattr(self.review, "_thread", None)):
            if th is not None and th is not threading.current_thread():
                th.join(timeout=5.0)  # none may read the recording once the caller closes it
        self.ann.save()
        if self._own_server:
            self.server.stop()
        else:  # dataset mode: the server serves the next recording
            self.server.scene.remove_click_callback("all")


def serve(ann: Annotation, *, host: str = "127.0.0.1", port: int = 8080, require_token: bool = True,
          allow_hosts: Sequence[str] = ()) -> AnnotatorApp:
    """Starts the app (returns at once; the server runs in background threads)."""
    return AnnotatorApp(ann, host=host, port=port, require_token=require_token, allow_hosts=allow_hosts)
