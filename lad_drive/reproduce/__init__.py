"""The reproduction study (issue 7) on the embedded benchmark: driver, aggregation, study-specific metrics/figures.

`make reproduce` (or ``python -m lad_drive.reproduce``) trains and evaluates the Table-3 and Table-4 rows over
several seeds and fills ``docs/results.md``. Results are from the *embedded* highway-env world, not LangAuto.
"""

from lad_drive.reproduce.config import load_study_config
from lad_drive.reproduce.mode_averaging import (
    MODE_OUTCOMES,
    classify_prediction,
    distance_to_convex_hull,
    mode_averaging_rates,
)

__all__ = ["MODE_OUTCOMES", "classify_prediction", "distance_to_convex_hull", "load_study_config",
           "mode_averaging_rates"]
