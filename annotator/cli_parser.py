"""Arguments of ``esuav annotate`` and ``esuav review`` (handlers: annotator/cli.py). A parser module: imports nothing heavy (see
dataset/cli.py)."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("annotate", help="annotate a recording in the browser (no FILE: the demo scene)",
                       description="Opens a recording (any supported format; RAW is indexed once) or a project "
                                   "file in a web app: seed trackers on the drones, propagate, fix, export.")
    p.add_argument("file", nargs="?", help="recording, PROJECT.json or a dataset folder (dataset mode; "
                                           "default: the built-in demo scene)")
    p.add_argument("--project", help="project file to autosave to (default: <recording>.esuav.json beside it)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080,
                   help="TCP port (default 8080; 0: any free one). A port in use is an error, never replaced")
    p.add_argument("--no-token", action="store_true",
                   help="do not ask for the launch token (only on a machine where every local user and web page "
                        "is trusted); Host and Origin are still checked")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="another host name the browser may use to reach the server (repeatable)")
    p.set_defaults(handler="annotator.cli:run")
    r = sub.add_parser("review", help="the review queue of a project: where its labels probably went wrong",
                       description="Replays a project headless (as far as the annotator had propagated) and lists "
                                   "the suspected problems, most suspect first (the annotator's review queue).")
    r.add_argument("project", help="PROJECT.json")
    r.add_argument("--json", action="store_true",
                   help='print {"problems": [{"t_us", "x", "y", "target", "tracker", "reason", "score"}, ...]}')
    r.add_argument("--all", action="store_true", help="also list the problems marked reviewed or dismissed")
    r.set_defaults(handler="annotator.cli:run_review")
