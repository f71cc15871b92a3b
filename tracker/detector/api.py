"""Detect a file: a recording streamed through the ASUMOT detector into a prediction event file.

This is the Python API that ``esuav detect`` (tracker/detector/cli.py) and ``esuav bench``
(eval/bench/run_detector.py) both call. The prediction file holds the input's events with per-event ``label``
(1 = UAV), ``target`` (UAV identity, 0 = none) and ``score`` (verifier confidence), and two tables:
``uav_tracks`` (one row per UAV per frame of ``config.frame_us``) and ``boxes`` (:func:`boxes_table`).
"""

from __future__ import annotations

import os
import time

import numpy as np

from dataset.errors import EsuavError
from dataset.eventfile import EventFileWriter
from dataset.progress import progress
from dataset.readers import open_recording
from dataset.recording import DEFAULT_CHUNK
from tracker.detector.config import DetectorConfig
from tracker.detector.pipeline import Detector
from tracker.detector.reporting import boxes_table
from tracker.detector.smoothing import LaggedDetector
from tracker.detector.verifier import Verifier


def detect_file(input_path: str | os.PathLike, out_path: str | os.PathLike, config: DetectorConfig | None = None,
                *, weights: str | os.PathLike | None = None, chunk_size: int = DEFAULT_CHUNK,
                compression: str | None = "lzf", show_progress: bool = False, threads: int = 1) -> dict:
    """Streams ``input_path`` (any supported format) through the detector into ``out_path`` (written atomically).

    Args:
        input_path: the recording.
        out_path: the prediction event file to write (.h5).
        config: the detector's configuration (default: ``DetectorConfig()``, the full ASUMOT model).
        weights: verifier weights (.npz from ``esuav train-verifier``, or its .pt; default: the packaged ones).
        chunk_size: events per streamed chunk.
        compression: HDF5 compression of the event arrays (``"lzf"``, ``"gzip"`` or None).
        show_progress: a progress bar on stderr.
        threads: BLAS threads of the verifier (1: one core).

    Returns:
        ``{"path", "events", "seconds", "uav_tracks", "rows", "stats"}``: the written file, the events read, the
        detector's wall time (s), the number of UAV identities, rows of ``uav_tracks``, and the detector's
        counters (``Detector.stats``: candidates, promoted, verifier patches, ...).

    Raises:
        EsuavError: unreadable input, or an output that cannot be written.
    """
    config = DetectorConfig() if config is None else config
    if config.lag_us < 0:
        raise EsuavError(f"lag_us must be >= 0 us, got {config.lag_us}")
    rec = open_recording(input_path)
    info = rec.info
    verifier = Verifier(weights, threads=threads) if config.use_mt else None
    det = Detector(width=info.width, height=info.height, config=config, verifier=verifier)
    t0 = time.perf_counter()
    attrs = {"source": "esuav detect", "detector": "ASUMOT", "detector_config": repr(config)}
    with EventFileWriter(out_path, width=info.width, height=info.height, compression=compression,
                         labels=("label", "target", "score"), attrs=attrs) as w:
        run = LaggedDetector(det, lag_us=config.lag_us)   # the detector itself when lag_us is 0

        def write(out) -> None:
            if out is not None:
                w.append(out[0], label=out[1], target=out[2], score=out[3])

        for ch in progress(rec.chunks(chunk_size), rec, enabled=show_progress, desc="detect"):
            write(run.process(ch))
        write(run.flush())
        tracks = run.finish()
        w.add_table("uav_tracks", tracks)
        w.add_table("boxes", boxes_table(tracks, config.frame_us))
    secs = time.perf_counter() - t0
    return {"path": os.fspath(out_path), "events": det.stats.events, "seconds": secs,
            "uav_tracks": len(np.unique(tracks["target"])), "rows": int(tracks["t_us"].size), "stats": det.stats}
