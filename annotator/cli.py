"""Handlers of ``esuav annotate [FILE | PROJECT.json | DATASET_DIR] [--project PATH] [--host 127.0.0.1]
[--port 8080] [--no-token] [--allow-host NAME]`` and ``esuav review PROJECT.json [--json] [--all]`` (arguments:
annotator/cli_parser.py)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dataset.errors import EsuavError


def _serve_until_interrupted(stop) -> None:
    """Blocks while the server threads serve; Ctrl-C (or SIGTERM, through the dispatcher) then calls ``stop``."""
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        stop()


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

    from annotator.startup import slow_step

    if args.file:
        path = Path(args.file)
    else:
        with slow_step("preparing the demo scene (generated once, then cached)"):
            path = demo_path()
    if not path.exists():
        raise EsuavError("no such file", path=path)
    if path.is_dir():
        return run_dataset(args, path)
    project = Path(args.project) if args.project else None
    if project is not None and not project.resolve().parent.is_dir():
        raise EsuavError("the project's folder does not exist", path=project)
    from annotator.access import check_port

    check_port(args.host, args.port)  # before the (maybe long) conversion of the recording
    with slow_step(f"opening {path.name}"):
        ann = Annotation.open(path, project=project, show_progress=True)
    try:
        ann.save()
        with slow_step("starting the web app (first run: compiling the render kernels)"):
            app = serve(ann, host=args.host, port=args.port, require_token=not args.no_token,
                        allow_hosts=args.allow_host)
    except OSError as e:
        ann.close()
        raise EsuavError(f"cannot listen on {args.host}:{args.port} ({e.strerror or e})") from None
    except BaseException:
        ann.close()
        raise
    print(f"esuav annotate: {ann.source.recording} -> {app.url}  (project {ann.project_path})", flush=True)
    def stop() -> None:
        app.stop()
        ann.close()

    _serve_until_interrupted(stop)
    return 0


def run_review(args: argparse.Namespace) -> int:
    import json
    import sys

    from annotator.model import Annotation
    from annotator.review import ReviewQueue

    path = Path(args.project)
    if path.suffix.lower() != ".json" or not path.is_file():
        raise EsuavError("not a project file (PROJECT.json)", path=path)
    ann = Annotation.open(path, show_progress=not args.json and sys.stderr.isatty())
    try:
        if ann.spec.trackers:
            print("esuav review: replaying the project ...", file=sys.stderr, flush=True)
        ann.wait()
        job = ann.jobs.current
        if job is not None and job.state == "failed":
            raise EsuavError(f"the replay failed: {job.message}", path=path)
        q = ReviewQueue(ann)
        q.refresh(force=True)
        items = q.found if args.all else q.open()
        if args.json:
            print(json.dumps({"problems": [p.to_json() for p in items]}))
            return 0
        st = q.status()
        t0 = ann.source.t_start_us
        print(f"{path.name}: {st['total']} problems ({st['open']} open, {st['reviewed']} reviewed, "
              f"{st['dismissed']} dismissed)")
        for i, p in enumerate(items, 1):
            trk = "-" if p.tracker is None else str(p.tracker)
            print(f"{i:4d}. {(p.t_us - t0) / 1e3:10.1f} ms  ({p.x:6.1f}, {p.y:6.1f}) px  UAV {p.target:<3d} "
                  f"tracker {trk:>4s}  {p.reason:<16s} score {p.score:.3f}")
    finally:
        ann.close()
    return 0


# -- dataset mode ---------------------------------------------------------------------------------------------
def run_dataset(args: argparse.Namespace, root: Path) -> int:
    """``esuav annotate DATASET_DIR``: the sequences of a dataset folder, one after the other (dataset mode)."""
    from annotator.dataset_app import DatasetBrowser
    from annotator.startup import slow_step

    from annotator.access import check_port

    if args.project:
        raise EsuavError("--project does not apply to a dataset folder (each sequence has its project.json)")
    check_port(args.host, args.port)
    with slow_step(f"opening the dataset {root.name}"):
        try:
            browser = DatasetBrowser(root, host=args.host, port=args.port, require_token=not args.no_token,
                                     allow_hosts=args.allow_host)
        except OSError as e:
            raise EsuavError(f"cannot listen on {args.host}:{args.port} ({e.strerror or e})") from None
    for e in browser.session.entries:
        if e.problem:
            print(f"esuav annotate: {e.name}: {e.problem}", flush=True)
    print(f"esuav annotate: dataset {root} ({len(browser.session.entries)} sequences) -> {browser.url}", flush=True)
    _serve_until_interrupted(browser.stop)
    return 0
