"""eval part of the ES-UAV toolkit: EV-UAV event-level detection metrics and FRED-style tracking metrics.

``evaluate(pairs)`` (eval.api) is the entry point; ``esuav eval GT PRED`` the command line.
"""

import importlib

# Names resolve on first use (PEP 562), so that the command line's parser modules under eval/ import without
# NumPy and h5py.
_WHERE = {
    "EvalResult": "eval.api", "evaluate": "eval.api", "evaluate_pair": "eval.api",
    "DetectionCounter": "eval.detection", "DetectionCounts": "eval.detection", "count_arrays": "eval.detection",
    "FA_VARIANTS": "eval.fa", "load_prediction": "eval.predictions",
}
__all__ = list(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'eval' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
