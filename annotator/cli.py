"""Handler of ``esuav annotate [FILE | PROJECT.json] [--project PATH] [--host 127.0.0.1] [--port 8080]``
(arguments: annotator/cli_parser.py)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dataset.errors import EsuavError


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
    ann = Annotation.open(path, project=project, show_progress=True)
    try:
        ann.save()
        app = serve(ann, host=args.host, port=args.port)
    except OSError as e:
        ann.close()
        raise EsuavError(f"cannot listen on {args.host}:{args.port} ({e.strerror or e})") from None
    print(f"esuav annotate: {ann.source.recording} -> http://{args.host}:{app.port}  (project {ann.project_path})",
          flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
        ann.close()
    return 0
