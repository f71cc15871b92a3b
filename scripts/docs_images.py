"""Regenerates the annotator guide's screenshots and end-to-end figures (docs/img).

    python scripts/docs_images.py [--out docs/img]

Runs the scripted browser session of the end-to-end test (``tests/annotator_walkthrough.py``: the demo
recording, headless Chromium at /usr/bin/chromium, the L hotkey, a click on drone 1, propagation, a 4x zoom,
the exports) on a copy of the demo in a temporary folder, then writes its screenshots
(``annotator_view.png``, ``annotator_propagated.png``, ``annotator_trackers.png``, ``annotator_zoom.png``,
``annotator_export.png``) and ``annotator_e2e.json`` (the exported labels' IoU, precision and recall against
the demo's ground truth over the events after the seed) into ``--out``. The test runs the same session with
its screenshots in a temporary folder, so a test run never touches docs/img.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from annotator_walkthrough import SHOTS, demo_copy, walkthrough  # noqa: E402
from browser_page import CHROMIUM  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "img", help="folder for the images (docs/img)")
    args = ap.parse_args(argv)
    if not os.path.exists(CHROMIUM):
        print(f"docs_images: {CHROMIUM} is missing (apt-get install chromium)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="esuav_docs_img_") as tmp:
        work = Path(tmp)
        obs = walkthrough(demo_copy(work / "work"), work / "shots")
        keys = ("drone", "seed_t_us", "seed_xy", "gt_xy", "iou_after_seed", "recall", "precision",
                "labelled_events", "gt_events_after_seed")
        result = {k: obs[k] for k in keys}
        args.out.mkdir(parents=True, exist_ok=True)
        for name in SHOTS:
            tmp_dst = args.out / f".{name}.part"
            shutil.copyfile(work / "shots" / name, tmp_dst)
            os.replace(tmp_dst, args.out / name)
        tmp_json = args.out / ".annotator_e2e.json.part"
        tmp_json.write_text(json.dumps(result, indent=1) + "\n")
        os.replace(tmp_json, args.out / "annotator_e2e.json")
    print(f"docs_images: wrote {len(SHOTS)} screenshots and annotator_e2e.json to {args.out}")
    print("annotator e2e:", json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
