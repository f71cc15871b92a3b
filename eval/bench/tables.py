"""Benchmark tables: the paper's detection, tracking and ablation tables, speed, and per-sequence results.

A table is a list of row dicts plus typed columns. Markdown shows the paper's units (percent for Pd, Acc, IoU,
IDF1, Rcll, Prcn, MOTA; ``10^-4`` for Fa); CSV and JSON hold the raw values (fractions, Fa per pixel per
bin) under the evaluator's lower-case metric names, so scripts never parse formatted text.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field

from dataset.atomic import json_clean

PCT, FA, NUM, INT, TEXT, CHECK, RATE = "pct", "fa", "num", "int", "text", "check", "rate"


@dataclass(frozen=True)
class Column:
    key: str
    header: str
    kind: str = TEXT


@dataclass
class Table:
    name: str
    title: str
    columns: list[Column]
    rows: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _fmt(v, kind: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if kind == PCT:
        return f"{100 * v:.1f}"
    if kind == FA:
        return f"{v / 1e-4:.3f}"
    if kind == NUM:
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    if kind == INT:
        return f"{int(v):,}"
    if kind == RATE:
        return f"{v:,.0f}"
    if kind == CHECK:
        return "✓" if v else "×"
    return str(v)


def to_markdown(t: Table) -> str:
    head = "| " + " | ".join(c.header for c in t.columns) + " |"
    align = "|" + "|".join("---" if c.kind in (TEXT, CHECK) else "---:" for c in t.columns) + "|"
    lines = [f"### {t.title}", "", head, align]
    lines += ["| " + " | ".join(_fmt(r.get(c.key), c.kind) for c in t.columns) + " |" for r in t.rows]
    if t.notes:
        lines += [""] + t.notes
    return "\n".join(lines) + "\n"


def to_csv(t: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c.key for c in t.columns])
    for r in t.rows:
        w.writerow(["" if (v := json_clean(r.get(c.key))) is None else v for c in t.columns])
    return buf.getvalue()


def to_json(t: Table) -> str:
    return json.dumps(json_clean({"name": t.name, "title": t.title, "columns": [c.key for c in t.columns],
                                  "rows": [{c.key: r.get(c.key) for c in t.columns} for r in t.rows],
                                  "notes": t.notes}), indent=2, allow_nan=False) + "\n"


DETECTION_COLUMNS = [Column("method", "Method"), Column("data_format", "Data Format"),
                     Column("pd", "Pd (%) ↑", PCT), Column("fa", "Fa (10^-4) ↓", FA),
                     Column("acc", "Acc (%) ↑", PCT), Column("iou", "IoU (%) ↑", PCT)]
TRACKING_COLUMNS = [Column("method", "Method"), Column("data_format", "Data Format"),
                    Column("idf1", "IDF1 (%) ↑", PCT), Column("recall", "Rcll (%) ↑", PCT),
                    Column("precision", "Prcn (%) ↑", PCT), Column("mota", "MOTA (%) ↑", PCT),
                    Column("gflops", "GFLOPs ↓", NUM)]
ABLATION_COLUMNS = [Column("var", "Var.", INT), Column("mcc", "MCC", CHECK), Column("mce", "MCE", CHECK),
                    Column("mt", "MT", CHECK), Column("idf1", "IDF1", PCT), Column("recall", "Rcll", PCT),
                    Column("precision", "Prcn", PCT), Column("mota", "MOTA", PCT)]
SPEED_COLUMNS = [Column("method", "Method"), Column("sequences", "Sequences", INT),
                 Column("n_events", "Events", INT), Column("seconds", "Detector time (s)", NUM),
                 Column("cpu_seconds", "CPU time (s)", NUM), Column("events_per_s", "Events/s ↑", RATE),
                 Column("gflops", "GFLOPs", NUM)]
PER_SEQUENCE_COLUMNS = [Column("method", "Method"), Column("sequence", "Sequence"),
                        Column("n_events", "Events", INT), Column("pd", "Pd (%)", PCT),
                        Column("fa", "Fa (10^-4)", FA), Column("acc", "Acc (%)", PCT),
                        Column("iou", "IoU (%)", PCT), Column("idf1", "IDF1 (%)", PCT),
                        Column("recall", "Rcll (%)", PCT), Column("precision", "Prcn (%)", PCT),
                        Column("mota", "MOTA (%)", PCT), Column("events_per_s", "Events/s", RATE),
                        Column("status", "Status")]
