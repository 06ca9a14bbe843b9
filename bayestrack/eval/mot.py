"""CLEAR MOT and identity metrics on the ground plane, computed by py-motmetrics.

Objects (ground truth) and hypotheses (tracks or detections) are matched frame by
frame on the Euclidean ground distance, gated at ``threshold`` metres.  The
distances handed to :class:`motmetrics.MOTAccumulator` are Euclidean, not squared:
motmetrics reports MOTP as the mean of the distances it was given, so MOTP comes out
in metres.  Everything motmetrics computes is taken from it; this module only adds
what it does not have: the calibration of the stated position covariances.

motmetrics 1.4 has no HOTA (it was merged upstream after the 1.4.0 release), so
HOTA, DetA, AssA and LocA come from :mod:`bayestrack.eval.hota`, which computes
TrackEval's HOTA on ground points.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial.distance import cdist

from bayestrack.errors import RecordingError
from bayestrack.eval.heights import height_metrics
from bayestrack.eval.hota import evaluate_hota
from bayestrack.io.tables import require_columns
from bayestrack.models.tempering import POSITION_DOF, credible_radius2

__all__ = ["evaluate_tracks", "evaluate_detections", "ellipse_coverage", "matched_errors",
           "CREDIBLE_LEVELS",
           "TRACK_METRICS", "DETECTION_METRICS"]

# motmetrics metric names reported for tracks; lower case is already motmetrics' style.
TRACK_METRICS = ("mota", "motp", "idf1", "idp", "idr", "num_switches", "num_false_positives",
                 "num_misses", "num_matches", "num_objects", "num_predictions", "precision",
                 "recall", "mostly_tracked", "partially_tracked", "mostly_lost",
                 "num_fragmentations", "num_unique_objects")
# Without identities only the per-frame matching means anything.
DETECTION_METRICS = ("mota", "motp", "num_false_positives", "num_misses", "num_matches",
                     "num_objects", "num_predictions", "precision", "recall")
CREDIBLE_LEVELS = (0.5, 0.9)
_COV = ("sxx", "sxy", "syy")


def _scored_frames(gt: pd.DataFrame, hyp: pd.DataFrame, frames) -> np.ndarray:
    """The frames to score: ``frames`` when given, else every frame of either table
    within the result's first..last frame (all truth frames for an empty result)."""
    if frames is not None:
        return np.unique(np.asarray(list(frames), dtype=np.int64))
    both = np.union1d(gt["frame"].to_numpy(np.int64), hyp["frame"].to_numpy(np.int64))
    if len(hyp):
        lo, hi = hyp["frame"].min(), hyp["frame"].max()
        both = both[(both >= lo) & (both <= hi)]
    return both


def _accumulate(gt: pd.DataFrame, hyp: pd.DataFrame, frames: np.ndarray, threshold: float,
                hyp_ids: str | None):
    """A filled MOTAccumulator.  With ``hyp_ids`` None (detections) every frame gets its
    own object and hypothesis ids, so nothing carries over between frames: no
    identity switches, plain per-frame Hungarian matching."""
    import motmetrics as mm

    acc = mm.MOTAccumulator(auto_id=False)
    gt_by = {f: g for f, g in gt.groupby("frame", sort=False)}
    hyp_by = {f: h for f, h in hyp.groupby("frame", sort=False)}
    fresh = 0  # detections: ids never reused (motmetrics 1.4 stores ids as floats)
    for f in frames:
        g = gt_by.get(f, gt.iloc[:0])
        h = hyp_by.get(f, hyp.iloc[:0])
        gxy = g[["x", "y"]].to_numpy(float)
        hxy = h[["x", "y"]].to_numpy(float)
        if hyp_ids is None:
            oids = list(range(fresh, fresh + len(g)))
            hids = list(range(fresh, fresh + len(h)))
            fresh += max(len(g), len(h))
        else:
            oids = g["id"].to_numpy().tolist()
            hids = h[hyp_ids].to_numpy().tolist()
        d = cdist(gxy, hxy) if len(gxy) and len(hxy) else np.empty((len(gxy), len(hxy)))
        d[d > threshold] = np.nan  # motmetrics: NaN means "may not be paired"
        acc.update(oids, hids, d, frameid=int(f))
    return acc


def _summary(acc, metrics) -> dict:
    import motmetrics as mm

    mh = mm.metrics.create()
    s = mh.compute(acc, metrics=list(metrics), name="result")
    out = {}
    for m in metrics:
        v = s[m].iloc[0]
        out[m] = int(v) if m.startswith(("num_", "mostly_", "partially_")) else float(v)
    return out


def matched_errors(truth, estimates, gate: float = 0.5):
    """Position errors (truth minus estimate) of the estimates matched one to one to
    the true positions of their frame (Hungarian on ground distance, pairs farther
    than ``gate`` metres left unmatched): what :func:`ellipse_coverage` scores.

    Parameters
    ----------
    truth : sequence of numpy.ndarray
        Per frame, the true positions (n_t, 2).
    estimates : sequence of bayestrack.inference.base.FrameEstimate
        Per frame, the estimate (its ``positions``).
    gate : float, optional
        Largest matched distance, metres.

    Returns
    -------
    errors : numpy.ndarray, shape (m, 2)
        The matched pairs' errors.
    rows : list of tuple of (int, int)
        Each pair's frame index (into ``estimates``) and estimate row.
    """
    from scipy.optimize import linear_sum_assignment

    errors, rows = [], []
    for t, (xy, est) in enumerate(zip(truth, estimates)):
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if not est.n or not len(xy):
            continue
        d = cdist(xy, est.positions)
        r, c = linear_sum_assignment(d)
        ok = d[r, c] < gate
        errors.append(xy[r[ok]] - est.positions[c[ok]])
        rows += [(t, int(k)) for k in c[ok]]
    return (np.concatenate(errors) if errors else np.zeros((0, 2))), rows


def ellipse_coverage(errors: np.ndarray, cov: np.ndarray,
                     levels: tuple[float, ...] = CREDIBLE_LEVELS,
                     dof: float = POSITION_DOF) -> dict:
    """How often the truth falls inside the stated credible ellipses.

    The level-``q`` ellipse of a reported covariance ``C`` is ``e^T C^-1 e <= r2``,
    ``r2`` of :func:`~bayestrack.models.tempering.credible_radius2`: the position read
    as a Student t of ``dof`` degrees of freedom and covariance ``C`` (``dof = inf``:
    a Gaussian, ``r2`` the chi-square quantile with 2 degrees of freedom).  A
    covariance that is not positive definite has an empty ellipse.

    Parameters
    ----------
    errors : array_like, shape (n, 2)
        Truth minus estimate, metres.
    cov : array_like, shape (n, 2, 2)
        The stated covariance of each estimate, m^2.
    levels : tuple of float, optional
        Credible levels of the ellipses.
    dof : float, optional
        Degrees of freedom the covariances are read with (the engines' claim,
        :data:`~bayestrack.models.tempering.POSITION_DOF`, by default).

    Returns
    -------
    dict
        ``num_calibration_pairs``, ``ellipse_coverage_50`` etc. (one per level: the
        fraction of errors inside that ellipse) and ``mean_nees`` (normalised
        estimation error squared, 2 for a calibrated tracker); NaN without pairs.
    """
    errors = np.asarray(errors, dtype=float).reshape(-1, 2)
    cov = np.asarray(cov, dtype=float).reshape(-1, 2, 2)
    out = {"num_calibration_pairs": int(len(errors))}
    if not len(errors):
        out.update({f"ellipse_coverage_{round(q * 100)}": float("nan") for q in levels})
        out["mean_nees"] = float("nan")
        return out
    sxx, sxy, syy = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    det = sxx * syy - sxy ** 2
    ex, ey = errors[:, 0], errors[:, 1]
    ok = (det > 0) & (sxx > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = np.where(ok, (syy * ex ** 2 - 2 * sxy * ex * ey + sxx * ey ** 2) / det, np.inf)
    for q in levels:
        out[f"ellipse_coverage_{round(q * 100)}"] = float(np.mean(d2 <= credible_radius2(q, dof)))
    out["mean_nees"] = float(np.mean(d2))
    return out


def _calibration(acc, gt: pd.DataFrame, tracks: pd.DataFrame) -> dict:
    """Credible-ellipse coverage over the matched (object, hypothesis) pairs."""
    ev = acc.mot_events
    matched = ev[ev["Type"].isin(["MATCH", "SWITCH"])]
    frames = matched.index.get_level_values("FrameId").to_numpy(np.int64)
    pairs = pd.DataFrame({"frame": frames, "id_gt": matched["OId"].to_numpy(),
                          "id_hyp": matched["HId"].to_numpy()})
    pairs = pairs.astype({"id_gt": gt["id"].dtype, "id_hyp": tracks["id"].dtype})
    pairs = pairs.merge(gt[["frame", "id", "x", "y"]].rename(columns={"id": "id_gt"}),
                        on=["frame", "id_gt"])
    pairs = pairs.merge(tracks[["frame", "id", "x", "y", *_COV]]
                        .rename(columns={"id": "id_hyp", "x": "hx", "y": "hy"}),
                        on=["frame", "id_hyp"])
    errors = pairs[["x", "y"]].to_numpy(float) - pairs[["hx", "hy"]].to_numpy(float)
    cov = np.stack([pairs["sxx"], pairs["sxy"], pairs["sxy"], pairs["syy"]],
                   axis=-1).reshape(-1, 2, 2)
    return ellipse_coverage(errors, cov)


def evaluate_tracks(gt_df: pd.DataFrame, tracks_df: pd.DataFrame, threshold: float = 0.5,
                    frames=None) -> dict:
    """CLEAR MOT, identity and HOTA metrics of tracks against the ground truth.

    A frame where the tracker reports nothing but people are present counts its
    misses.  MOTP is the mean Euclidean distance of the matches, in metres.

    Parameters
    ----------
    gt_df : pandas.DataFrame
        Ground truth, columns ``frame, id, x, y``.
    tracks_df : pandas.DataFrame
        Tracks, columns ``frame, id, x, y`` and optionally ``sxx, sxy, syy``.
    threshold : float, optional
        Largest ground distance of a match, metres.
    frames : iterable of int, optional
        The frames scored (default: every frame of either table within the first to
        last frame of the tracks).

    Returns
    -------
    dict
        ``kind``, ``threshold``, ``num_frames``, the motmetrics values of
        :data:`TRACK_METRICS`, ``hota``, ``deta``, ``assa`` and ``loca``
        (:func:`bayestrack.eval.hota.evaluate_hota`) and, with covariance columns,
        the calibration of :func:`ellipse_coverage` over the matches; with heights in
        the truth (and the tracks), recall by height band and the height error
        (:func:`bayestrack.eval.heights.height_metrics`).

    Raises
    ------
    bayestrack.errors.RecordingError
        If a column is missing, ``threshold`` is not positive or a track id appears
        twice in a frame.
    """
    require_columns(gt_df, ("frame", "id", "x", "y"), "ground truth")
    require_columns(tracks_df, ("frame", "id", "x", "y"), "tracks")
    if threshold <= 0:
        raise RecordingError(f"threshold must be positive, got {threshold}")
    dup = tracks_df.duplicated(["frame", "id"])
    if dup.any():
        r = tracks_df[dup].iloc[0]
        raise RecordingError(f"track id {r['id']} appears twice in frame {r['frame']}")
    scored = _scored_frames(gt_df, tracks_df, frames)
    gt = gt_df[gt_df["frame"].isin(scored)]
    tracks = tracks_df[tracks_df["frame"].isin(scored)]
    acc = _accumulate(gt, tracks, scored, threshold, hyp_ids="id")
    out = {"kind": "tracks", "threshold": float(threshold), "num_frames": int(len(scored))}
    out.update(_summary(acc, TRACK_METRICS))
    out.update(evaluate_hota(gt, tracks, threshold))
    if all(c in tracks.columns for c in _COV):
        out.update(_calibration(acc, gt, tracks))
    out.update(height_metrics(gt, tracks, scored, threshold))
    return out


def evaluate_detections(gt_df: pd.DataFrame, detections_df: pd.DataFrame,
                        threshold: float = 0.5, frames=None) -> dict:
    """Detection-level CLEAR MOT: each frame matched on its own.

    Without identities there are no switches and no IDF1.

    Parameters
    ----------
    gt_df : pandas.DataFrame
        Ground truth, columns ``frame, id, x, y``.
    detections_df : pandas.DataFrame
        Detections, columns ``frame, x, y`` and optionally ``score``.
    threshold : float, optional
        Largest ground distance of a match, metres.
    frames : iterable of int, optional
        The frames scored, as in :func:`evaluate_tracks`.

    Returns
    -------
    dict
        ``kind``, ``threshold``, ``num_frames`` and the values of
        :data:`DETECTION_METRICS` (MOTA, MOTP in metres, false positives, misses,
        precision, recall).

    Raises
    ------
    bayestrack.errors.RecordingError
        If a column is missing or ``threshold`` is not positive.
    """
    require_columns(gt_df, ("frame", "id", "x", "y"), "ground truth")
    require_columns(detections_df, ("frame", "x", "y"), "detections")
    if threshold <= 0:
        raise RecordingError(f"threshold must be positive, got {threshold}")
    scored = _scored_frames(gt_df, detections_df, frames)
    gt = gt_df[gt_df["frame"].isin(scored)]
    det = detections_df[detections_df["frame"].isin(scored)]
    acc = _accumulate(gt, det, scored, threshold, hyp_ids=None)
    out = {"kind": "detections", "threshold": float(threshold),
           "num_frames": int(len(scored))}
    out.update(_summary(acc, DETECTION_METRICS))
    out.update(height_metrics(gt, det, scored, threshold))
    return out
