"""Evaluation: CLEAR MOT and identity metrics (py-motmetrics on the ground plane),
TrackEval's HOTA on ground points, count accuracy and calibration, credible-ellipse
coverage, and method comparisons.

- :func:`evaluate_tracks`, :func:`evaluate_detections` (:mod:`bayestrack.eval.mot`;
  HOTA from :mod:`bayestrack.eval.hota`)
- :func:`evaluate_counts` (:mod:`bayestrack.eval.counts`)
- :func:`evaluate_result`: any result table (or MOTChallenge file) against a
  recording's ground truth
- :func:`compare`: every method on every recording and seed, on Dask or serially
"""
from bayestrack.eval.counts import (calibration_table, confident_mode_accuracy,
                                    counts_from_tracks, evaluate_counts, posterior_columns)
from bayestrack.eval.mot import (ellipse_coverage, evaluate_detections, evaluate_tracks,
                                 matched_errors)
from bayestrack.eval.comparison import compare
from bayestrack.eval.result import evaluate_result, read_result, result_kind

__all__ = ["evaluate_tracks", "evaluate_detections", "evaluate_counts", "evaluate_result",
           "ellipse_coverage", "matched_errors", "calibration_table", "confident_mode_accuracy", "counts_from_tracks",
           "posterior_columns", "read_result", "result_kind", "compare"]
