"""``esuav info`` and ``esuav convert``."""

from __future__ import annotations

import argparse
import json
import os


from dataset.errors import EsuavError
from dataset.eventfile import EventFileWriter
from dataset.progress import progress
from dataset.readers import open_recording
from dataset.recording import DEFAULT_CHUNK


def _add_reader_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", default=None, help="force the input format instead of sniffing it")
    p.add_argument("--width", type=int, default=None, help="sensor width, px (RAW files without geometry)")
    p.add_argument("--height", type=int, default=None, help="sensor height, px")
    p.add_argument("--time-unit", choices=["us", "ms", "s"], default=None,
                   help="CSV/TXT only: unit of the time column (default: us for integers, s for decimals)")


def _reader_options(args) -> dict:
    opts = {}
    if args.width is not None or args.height is not None:
        if args.width is None or args.height is None or args.width <= 0 or args.height <= 0:
            raise EsuavError("--width and --height must be given together, as positive integers")
        opts.update(width=args.width, height=args.height)
    if getattr(args, "time_unit", None):
        opts["time_unit"] = args.time_unit
    return opts


def register(sub) -> None:
    p = sub.add_parser("info", help="format, resolution, event count, duration, rate")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_reader_options(p)
    p.set_defaults(handler=cmd_info)

    p = sub.add_parser("convert", help="any supported format -> the event file (.h5)")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="events per streamed chunk")
    _add_reader_options(p)
    p.set_defaults(handler=cmd_convert)
    from dataset.build_cli import register as _rb; _rb(sub)  # noqa: E702  esuav dataset build / check
    from dataset.synth_cli import register as _rs; _rs(sub)  # noqa: E702  esuav synth


def scan(rec, chunk_size: int = DEFAULT_CHUNK, *, show_progress: bool = False) -> dict:
    """Counts events and the time span by streaming the whole recording (one pass: dataset/summary.py)."""
    from dataset.summary import summarize

    return summarize(rec, chunk_size, show_progress=show_progress)


def cmd_info(args) -> int:
    rec = open_recording(args.file, format=args.format, **_reader_options(args))
    info = rec.info
    if info.n_events is not None and info.t_start_us is not None:
        n, t0, t1 = info.n_events, info.t_start_us, info.t_end_us
    else:
        from dataset.summary import SCAN_CHUNK

        s = scan(rec, SCAN_CHUNK, show_progress=True)
        n, t0, t1 = s["n_events"], s["t_start_us"], s["t_end_us"]
    duration = (t1 - t0) / 1e6 if n else 0.0
    out = {
        "file": info.source,
        "format": info.format,
        "width": info.width,
        "height": info.height,
        "events": n,
        "t_start_us": t0,
        "t_end_us": t1,
        "duration_s": duration,
        "rate_ev_per_s": (n / duration) if duration > 0 else None,
    }
    stats = getattr(rec, "stats", None)
    if stats:  # decoder counters (RAW / DAT): TIME_LOW back-steps, events clamped to the running max t
        out.update(stats)
    if getattr(rec, "label_names", ()):
        out["labels"] = list(rec.label_names)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>14}: {v}")
    return 0


def _fixed_mmap_threshold() -> None:
    """Pins glibc's mmap threshold at 1 MiB so large chunk buffers are mmapped and returned to the OS when
    freed. By default the threshold grows after the first large free, and the mix of chunk-sized arrays and
    HDF5's per-chunk compression buffers then fragments the heap: peak RSS crept up with file length (about
    +50 MiB from 10 to 40 chunks); pinned, it stays flat (docs/formats.md). No-op off glibc."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 20)  # M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        pass


def cmd_convert(args) -> int:
    _fixed_mmap_threshold()
    if args.chunk <= 0:
        raise EsuavError(f"--chunk must be positive, got {args.chunk}")
    if os.path.abspath(args.input) == os.path.abspath(args.output):
        raise EsuavError("output would overwrite the input", path=args.output)
    rec = open_recording(args.input, format=args.format, **_reader_options(args))
    info = rec.info
    compression = None if args.compression == "none" else args.compression
    attrs = {"source": os.path.basename(info.source), "source_format": info.format}
    labels = tuple(getattr(rec, "label_names", ()))
    # compression on a writer thread, overlapped with decoding (the second core, when there is one)
    with EventFileWriter(args.output, width=info.width, height=info.height, compression=compression,
                         labels=labels, attrs=attrs, writer_thread=True) as w:
        if labels:  # EV-UAV npz: per-event label / target travel with the events
            for chunk, lab in rec.chunks_with_labels(args.chunk):
                w.append(chunk, **lab)
        else:
            for chunk in progress(rec.chunks(args.chunk), rec, desc="convert"):
                w.append(chunk)
        if w.n == 0:
            raise EsuavError("recording holds no events", path=args.input)
    stats = getattr(rec, "stats", None) or {}
    note = ""
    if stats.get("events_clamped"):
        note = (f" ({stats['events_clamped']} events had t below the running maximum and were clamped to it; "
                f"largest time back-step {stats['max_backstep_us']} us)")
    print(f"wrote {w.n} events to {args.output}{note}")
    return 0
