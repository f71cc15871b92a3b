"""Dataset mode in the browser: one server, the sequences of a dataset folder opened one after the other.

Only renders and forwards: the list, the status and the export are :mod:`annotator.dataset_mode`. Opening a
sequence rebuilds the page for it (an :class:`annotator.app.AnnotatorApp` on the same server, with the Dataset
tab); leaving one saves its project and its review summary. ``version`` counts the sequences opened (tests
wait on it).
"""

from __future__ import annotations

import threading

import viser

from dataset.errors import EsuavError

from annotator import dataset_mode as DM


class DatasetBrowser:
    """Serves a dataset folder.

    Args:
        root: the dataset folder (docs/dataset.md).
        host, port: where to listen (port 0: any free one; see :attr:`port`).
        require_token, allow_hosts: who may use the server, as for :class:`annotator.app.AnnotatorApp`
            (``annotator/access.py``; the URL to open, with its token, is :attr:`url`).
        make_detector: the proposals' detector factory (default: the ASUMOT detector).
        first: the sequence to open first (default: the first one not reviewed, else the first openable).
    """

    def __init__(self, root, *, host: str = "127.0.0.1", port: int = 8080, make_detector=None,
                 first: str | None = None, require_token: bool = True, allow_hosts=()) -> None:
        from annotator import access

        self.session = DM.DatasetSession(root)
        ok = [e for e in self.session.entries if e.openable]
        if not ok:
            raise EsuavError("no sequence of this dataset can be opened: " + "; ".join(
                f"{e.name}: {e.problem}" for e in self.session.entries), path=root)
        self.make_detector = make_detector
        self.token = access.new_token() if require_token else None
        self.access = access.AccessPolicy(access.host_names(host, allow_hosts), self.token)
        self.server = access.start_server(host=host, port=port, label="ES-UAV annotator (dataset)",
                                          policy=self.access)
        self.port = self.server.get_port()
        self.url = access.app_url(host, self.port, self.token)
        self.app = None
        self.version = 0
        self._lock = threading.RLock()
        start = first or next((e.name for e in ok if e.status != DM.REVIEWED), ok[0].name)
        self.open(start)

    @property
    def ann(self):
        return None if self.app is None else self.app.ann

    def open(self, name: str) -> None:
        """Opens sequence ``name`` (the current one is saved first). A sequence that fails to open leaves the
        current one open and raises :class:`EsuavError`."""
        from annotator.app import AnnotatorApp
        from annotator.proposals import Proposals, default_detector

        with self._lock:
            self.session.refresh()
            e = self.session.get(name)
            ann = DM.open_entry(e)
            old = self.app
            if old is not None:
                self._leave(old)
            self.server.gui.reset()
            self.server.scene.reset()
            props = Proposals(ann, make_detector=self.make_detector or default_detector)
            self.session.current = name
            self.session.refresh()
            self.app = AnnotatorApp(ann, server=self.server, token=self.token, dataset=self, proposals=props)
            self.version += 1

    def _leave(self, app) -> None:
        ann = app.ann
        try:
            if not ann.jobs.busy() and ann.spec.trackers:
                DM.summarise(ann)
        finally:
            app.stop()
            ann.close()

    def step(self, k: int) -> None:
        """Opens the next (``+1``) or previous (``-1``) openable sequence."""
        self.session.refresh()
        self.open(self.session.neighbour(k).name)

    def export(self) -> dict:
        """Exports the open sequence (``labels.h5``, ``meta.json``, the project's summaries)."""
        with self._lock:
            e = self.session.get(self.session.current)
            res = DM.export_entry(self.app.ann, e)
            self.session.refresh()
            return res

    def stop(self) -> None:
        with self._lock:
            if self.app is not None:
                self._leave(self.app)
                self.app = None
            self.server.stop()
