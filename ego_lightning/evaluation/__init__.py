"""The paper's metrics (SPEC §5) and the predictions file (SPEC §8)."""

from ego_lightning.evaluation.metrics import (
    DEFAULT_THRESHOLD_CANDIDATES,
    METRIC_KEYS,
    FrameRecord,
    apply_threshold,
    choose_score_threshold,
    evaluate,
    format_table,
    map50,
    no_motion_records,
    one_box_per_class,
    paired_distances,
    select_predictions,
    summarize,
    threshold_curve,
)
from ego_lightning.evaluation.predictions import (
    prediction_lines,
    read_predictions,
    recompute_metrics,
    records_from_lines,
    write_predictions,
)
from ego_lightning.utils.io import json_safe

__all__ = [
    "DEFAULT_THRESHOLD_CANDIDATES",
    "METRIC_KEYS",
    "FrameRecord",
    "apply_threshold",
    "choose_score_threshold",
    "evaluate",
    "format_table",
    "json_safe",
    "map50",
    "no_motion_records",
    "one_box_per_class",
    "paired_distances",
    "prediction_lines",
    "read_predictions",
    "recompute_metrics",
    "records_from_lines",
    "select_predictions",
    "summarize",
    "threshold_curve",
    "write_predictions",
]
