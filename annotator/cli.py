"""``esuav annotate [FILE | PROJECT.json] [--project PATH] [--host 127.0.0.1] [--port 8080] [--no-token]
[--allow-host NAME]``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dataset.errors import EsuavError


def register(sub) -> None:
    p = sub.add_parser("annotate", help="annotate a recording in the browser (no FILE: the demo scene)",
                       description="Opens a recording (any supported format; RAW is indexed once) or a project "
                                   "file in a web app: seed trackers on the drones, propagate, fix, export.")
    p.add_argument("file", nargs="?", help="recording or PROJECT.json (default: the built-in demo scene)")
    p.add_argument("--project", help="project file to autosave to (default: <recording>.esuav.json beside it)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080,
                   help="TCP port (default 8080; 0: any free one). A port in use is an error, never replaced")
    p.add_argument("--no-token", action="store_true",
                   help="do not ask for the launch token (only on a machine where every local user and web page "
                        "is trusted); Host and Origin are still checked")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="another host name the browser may use to reach the server (repeatable)")
    p.set_defaults(handler=run)


def demo_path() -> Path:
    """The cached demo recording (dataset.synth)."""
    try:
        from dataset.synth import demo_recording
    except ImportError as e:
        raise EsuavError(f"the demo scene is not available ({e}); pass a recording") from None
    return Path(demo_recording())


def run(args: argparse.Namespace) -> int:
    from annotator.app import serve
    from annotator.model import Annotation

    path = Path(args.file) if args.file else demo_path()
    if not path.exists():
        raise EsuavError("no such file", path=path)
    project = Path(args.project) if args.project else None
    if project is not None and not project.resolve().parent.is_dir():
        raise EsuavError("the project's folder does not exist", path=project)
    from annotator.access import check_port

    check_port(args.host, args.port)  # before the (maybe long) conversion of the recording
    ann = Annotation.open(path, project=project, show_progress=True)
    try:
        ann.save()
        app = serve(ann, host=args.host, port=args.port, require_token=not args.no_token,
                    allow_hosts=args.allow_host)
    except OSError as e:
        ann.close()
        raise EsuavError(f"cannot listen on {args.host}:{args.port} ({e.strerror or e})") from None
    except BaseException:
        ann.close()
        raise
    print(f"esuav annotate: {ann.source.recording} -> {app.url}  (project {ann.project_path})", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
        ann.close()
    return 0
