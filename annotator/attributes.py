"""Per-UAV attributes: what the object is (``class``: drone / bird / other) and how it moves (motion ``tags``,
the motion types of ``dataset.build.motion``: hovering, abrupt turn, entry/exit, linear flight, composite).

They live in the project's ``uavs`` list (docs/dev/tracker_api.md) as ``{"target": k, "class": ..., "tags": [...]}``, one
entry per UAV (other keys of an entry are kept), and are written to the sequence's ``meta.json`` on export
(:func:`meta_of`): ``uavs`` (the entries) and ``motion`` (the tags of the drones, in :data:`TAGS` order), which
``esuav dataset build`` reads as the sequence's motion types. Plain Python.
"""

from __future__ import annotations

from dataset.errors import EsuavError

CLASSES = ("drone", "bird", "other")
TAGS = ("hovering", "abrupt turn", "entry/exit", "linear flight", "composite")


def check_entry(e: dict, *, where: str = "uav") -> dict:
    """A validated copy of one ``uavs`` entry (``class`` and ``tags`` checked when present)."""
    if not isinstance(e, dict):
        raise EsuavError(f"{where} is not an object")
    tg = e.get("target")
    if isinstance(tg, bool) or not isinstance(tg, int) or tg < 1:
        raise EsuavError(f"{where}.target must be an integer >= 1, got {tg!r}")
    out = dict(e)
    if "class" in e and e["class"] not in CLASSES:
        raise EsuavError(f"{where}.class must be one of {', '.join(CLASSES)}, got {e['class']!r}")
    if "tags" in e:
        tags = e["tags"]
        if not isinstance(tags, list) or any(t not in TAGS for t in tags):
            raise EsuavError(f"{where}.tags must be a list of {', '.join(TAGS)}, got {tags!r}")
        out["tags"] = [t for t in TAGS if t in tags]
    return out


def check_entries(entries) -> list[dict]:
    """Validates a project's ``uavs`` list (None: empty); one entry per target."""
    if entries is None:
        return []
    if not isinstance(entries, list):
        raise EsuavError("'uavs' must be a list")
    out, seen = [], set()
    for k, e in enumerate(entries):
        e = check_entry(e, where=f"uavs[{k}]")
        if e["target"] in seen:
            raise EsuavError(f"uavs[{k}]: duplicate entry for UAV {e['target']}")
        seen.add(e["target"])
        out.append(e)
    return out


def with_attributes(entries: list[dict], target: int, *, cls: str | None = None,
                    tags: list[str] | None = None) -> list[dict]:
    """``entries`` with UAV ``target``'s class and / or tags set (its other keys kept), sorted by target."""
    old = next((e for e in entries if e.get("target") == target), {"target": int(target)})
    new = dict(old)
    if cls is not None:
        new["class"] = cls
    if tags is not None:
        new["tags"] = list(tags)
    new = check_entry(new, where=f"UAV {target}")
    return sorted([e for e in entries if e.get("target") != target] + [new], key=lambda e: e["target"])


def attributes_of(entries: list[dict], target: int) -> tuple[str, list[str]]:
    """``(class, tags)`` of a UAV (defaults: drone, no tags)."""
    e = next((e for e in entries if e.get("target") == target), {})
    return e.get("class", "drone"), list(e.get("tags", []))


def meta_of(entries: list[dict]) -> dict:
    """What export writes into ``meta.json``: ``{"uavs": [{"target", "class", "tags"}, ...]}`` and, when a
    drone has tags, ``"motion"``: the union of the drones' tags in :data:`TAGS` order."""
    uavs = [{"target": e["target"], "class": e.get("class", "drone"), "tags": list(e.get("tags", []))}
            for e in sorted(entries, key=lambda e: e["target"])]
    out: dict = {"uavs": uavs}
    motion = [t for t in TAGS if any(t in u["tags"] for u in uavs if u["class"] == "drone")]
    if motion:
        out["motion"] = motion
    return out
