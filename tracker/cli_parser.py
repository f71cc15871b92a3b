"""Arguments of ``esuav label`` (handler: tracker/cli.py). A parser module: imports nothing heavy (see
dataset/cli.py)."""

from __future__ import annotations

from dataset.defaults import DEFAULT_CHUNK


def register(sub) -> None:
    p = sub.add_parser("label", help="replay an annotation project headless -> labelled event file")
    p.add_argument("project", help="annotation project (.json)")
    p.add_argument("--out", required=True, help="labelled event file to write (.h5)")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="events per streamed chunk")
    p.add_argument("--compression", choices=["lzf", "gzip", "none"], default="lzf")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    p.set_defaults(handler="tracker.cli:cmd_label")
