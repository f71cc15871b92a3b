"""Runs one detector spec on one labelled event file, writing a prediction event file row-aligned with it.

The detector reads the events of ``labels.h5`` (the dataset check guarantees they are the recording's events,
same count and hash), so its per-event prediction is row-aligned with the ground truth; detectors never see
the label arrays (the oracle excepted, by definition).
"""

from __future__ import annotations

import os

from dataset.errors import EsuavError
from eval.bench.detectors import DetectorSpec


def run_detector(spec: DetectorSpec, labels: str | os.PathLike, pred: str | os.PathLike, *,
                 sequence: str) -> dict:
    """Writes ``pred`` for ``labels``; returns facts about the run (``gflops`` when the detector reports it).

    An external detector writes nothing: its ``pred_path`` (the file found for the sequence) is evaluated.
    """
    labels, pred = os.fspath(labels), os.fspath(pred)
    os.makedirs(os.path.dirname(os.path.abspath(pred)), exist_ok=True)
    if spec.kind == "frame":
        from eval.bench.frame_baseline import FrameBaselineParams, run_frame_baseline

        try:
            params = FrameBaselineParams(**spec.options)
        except TypeError as e:
            raise EsuavError(f"bad frame-baseline option ({e})") from None
        info = run_frame_baseline(labels, pred, params=params)
        info.setdefault("gflops", None)
        return info
    if spec.kind == "oracle":
        from eval.bench.oracle import run_oracle

        return run_oracle(labels, pred)
    if spec.kind == "asumot":
        return _run_asumot(spec, labels, pred)
    if spec.kind == "external":
        from eval.bench.external import external_gflops, find_external

        path = spec.options["path"]
        return {"pred_path": os.path.abspath(find_external(path, sequence)), "external": True,
                "gflops": external_gflops(path)}
    raise EsuavError(f"unknown detector kind {spec.kind!r}")


def _run_asumot(spec: DetectorSpec, labels: str, pred: str) -> dict:
    """The ASUMOT detector through its Python API, :func:`tracker.detector.api.detect_file` (what
    ``esuav detect`` runs).

    GFLOPs: the detector's own report when its prediction file carries one (a ``gflops`` root attribute);
    otherwise the verifier's cost per 33.33 ms frame, ``flops_per_patch * patches / frames / 1e9``, with
    ``frames`` the sequence's duration over 33.33 ms (the unit of the frame methods' GFLOPs column). The
    per-event Numba parts (association, EKF, SAE) are not counted, as in the paper's column.
    """
    from tracker.detector.api import detect_file
    from tracker.detector.config import DetectorConfig

    sw = spec.switches
    cfg = DetectorConfig(use_mcc=sw["use_mcc"], use_mce=sw["use_mce"], use_mt=sw["use_mt"], tiny=sw["tiny"],
                         lag_us=int(spec.options.get("lag_us", 0)))
    res = detect_file(labels, pred, cfg)
    st = res["stats"]
    info = {"uav_tracks": res["uav_tracks"], "patches": st.patches, "candidates": st.candidates,
            "promoted": st.promoted}
    g = _gflops_of(pred)
    if g is None:
        g = 0.0
        if sw["use_mt"] and info["patches"]:
            from dataset.eventfile import EventFile
            from tracker.detector.verifier_net import flops_per_patch

            with EventFile(labels) as ef:
                dur = max(int(ef.info.t_end_us) - int(ef.info.t_start_us), 1)
            frames = max(dur / cfg.frame_us, 1.0)
            info["flops_per_patch"] = flops_per_patch()
            g = info["flops_per_patch"] * info["patches"] / frames / 1e9
    info["gflops"] = g
    return info


def _gflops_of(pred: str) -> float | None:
    """The detector's flops report: a root attribute of the prediction file, when present."""
    from dataset.eventfile import EventFile

    with EventFile(pred) as ef:
        extra = ef.info.extra
    for key in ("gflops", "verifier_gflops", "flops_g"):
        if key in extra:
            try:
                return float(extra[key])
            except (TypeError, ValueError):
                return None
    if "flops" in extra:
        try:
            return float(extra["flops"]) / 1e9
        except (TypeError, ValueError):
            return None
    return None
