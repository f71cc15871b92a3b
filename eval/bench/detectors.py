"""The detectors a benchmark can run, by name, and how ``--detectors`` names them.

=================== ======== =====================================================================================
name                kind     what
=================== ======== =====================================================================================
``asumot``          asumot   the full ASUMOT detector (``esuav detect``)
``asumot-tiny``     asumot   ASUMOT-Tiny, intermittent motion estimation (``--tiny``)
``asumot-no-mcc``   asumot   ablation: no motion-consistency clustering (``--no-mcc``)
``asumot-no-mce``   asumot   ablation: linear-regression trigger instead of MCE (``--no-mce``)
``asumot-no-mt``    asumot   ablation: no multi-task verifier (``--no-mt``)
``asumot-lag300``   asumot   ASUMOT with 300 ms of fixed-lag smoothing (``--lag-ms 300``): the labels of a file,
                             not of a live detector (not in the default set)
``blob``            asumot   the blob-level tracker, one blob one object: no MCC, no verifier, plane-fit trigger
                             (AEMOT-like; ``--no-mcc --no-mt --no-mce``)
``frame``           frame    the event-frame baseline (:mod:`eval.bench.frame_baseline`)
``oracle``          oracle   the ground truth itself (a sanity row: Pd = Acc = IoU = 1, Fa = 0)
``external:N=PATH`` external predictions of another method read from files; ``PATH`` is a folder holding
                             ``<sequence>.<ext>`` or a pattern with ``{sequence}``; ``N`` is the table row name
=================== ======== =====================================================================================

A spec is plain JSON-able data, so a job that carries it runs unchanged in another process or on a cluster.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

from dataset.errors import EsuavError

@dataclass(frozen=True)
class DetectorSpec:
    """One detector of a benchmark.

    Attributes:
        name: its name in ``--detectors`` and in the tables.
        kind: ``asumot``, ``frame``, ``oracle`` or ``external``.
        options: kind-specific options (JSON-able): for ``asumot`` the switches ``use_mcc``, ``use_mce``,
            ``use_mt``, ``tiny`` and the smoothing lag ``lag_us`` (us, 0 by default); for ``external`` the ``path`` (folder or ``{sequence}`` pattern); for
            ``frame`` any :class:`~eval.bench.frame_baseline.FrameBaselineParams` field.
        label: the row label in the tables.
        data_format: the "Data Format" column (Event-Stream, Event-Frame, ...).
    """

    name: str
    kind: str
    options: dict = field(default_factory=dict)
    label: str = ""
    data_format: str = "Event-Stream"

    def key(self) -> str:
        """A short hash of everything that determines the detector's output."""
        blob = json.dumps({"kind": self.kind, "options": self.options}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "DetectorSpec":
        return cls(**d)

    @property
    def switches(self) -> dict:
        """ASUMOT switches with their defaults (MCC, MCE, MT on; Tiny off)."""
        o = self.options
        return {"use_mcc": o.get("use_mcc", True), "use_mce": o.get("use_mce", True),
                "use_mt": o.get("use_mt", True), "tiny": o.get("tiny", False)}


def _asumot(name: str, label: str, **switches) -> DetectorSpec:
    return DetectorSpec(name, "asumot", dict(switches), label)


BUILTIN: dict[str, DetectorSpec] = {s.name: s for s in (
    _asumot("asumot", "ASUMOT"),
    _asumot("asumot-tiny", "ASUMOT-Tiny", tiny=True),
    _asumot("asumot-no-mcc", "ASUMOT w/o MCC", use_mcc=False),
    _asumot("asumot-no-mce", "ASUMOT w/o MCE", use_mce=False),
    _asumot("asumot-no-mt", "ASUMOT w/o MT", use_mt=False),
    _asumot("blob", "Blob-level tracker", use_mcc=False, use_mt=False, use_mce=False),
    DetectorSpec("asumot-lag300", "asumot", {"lag_us": 300_000}, "ASUMOT, 300 ms lag (files)"),
    DetectorSpec("frame", "frame", {}, "Event-frame CC + IoU", "Event-Frame"),
    DetectorSpec("oracle", "oracle", {}, "Oracle (ground truth)", "Labels"),
)}
DEFAULT_DETECTORS = ("asumot", "asumot-tiny", "blob", "frame", "asumot-no-mcc", "asumot-no-mce", "asumot-no-mt")
ABLATION = ("asumot-no-mcc", "asumot-no-mt", "asumot-no-mce", "asumot")  # the paper's order (Var. 1-4)


def parse_detector(text: str) -> DetectorSpec:
    """A spec from its ``--detectors`` name (see the module docstring).

    Raises:
        EsuavError: unknown name or malformed ``external:`` spec.
    """
    text = text.strip()
    if text.startswith("external:"):
        body = text[len("external:"):]
        name, sep, path = body.partition("=")
        if not sep or not name or not path:
            raise EsuavError(f"external detector spec {text!r} must read external:NAME=PATH")
        if not all(c.isalnum() or c in "-_." for c in name):
            raise EsuavError(f"external detector name {name!r} may hold only letters, digits, '-', '_', '.'")
        return DetectorSpec(name, "external", {"path": path}, name, "External")
    if text in BUILTIN:
        return BUILTIN[text]
    raise EsuavError(f"unknown detector {text!r} (built in: {', '.join(BUILTIN)}; or external:NAME=PATH)")


def parse_detectors(items) -> list[DetectorSpec]:
    """Specs of a ``--detectors`` list (names may also be comma-separated); duplicate names are refused."""
    specs, seen = [], set()
    for item in items:
        for part in str(item).split(","):
            if not part.strip():
                continue
            s = parse_detector(part)
            if s.name in seen:
                raise EsuavError(f"detector {s.name!r} given twice")
            seen.add(s.name)
            specs.append(s)
    if not specs:
        raise EsuavError("no detector given")
    return specs


def asumot_available() -> bool:
    """Whether the ASUMOT detector can run here: its Python API (:mod:`tracker.detector.api`) and PyTorch, which
    its verifier needs, are installed. Looks the modules up without importing them."""
    from importlib.util import find_spec

    return find_spec("torch") is not None and find_spec("tracker.detector.api") is not None
