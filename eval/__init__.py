"""eval part of the ES-UAV toolkit: EV-UAV event-level detection metrics and FRED-style tracking metrics.

``evaluate(pairs)`` (eval.api) is the entry point; ``esuav eval GT PRED`` the command line.
"""

from eval.api import EvalResult, evaluate, evaluate_pair  # noqa: F401
from eval.detection import DetectionCounter, DetectionCounts, count_arrays  # noqa: F401
from eval.fa import FA_VARIANTS  # noqa: F401
from eval.predictions import load_prediction  # noqa: F401
