"""CLEAR MOT / IDF1 of bayestrack.eval against py-motmetrics called directly, on
hand-made hypotheses with known faults, and the credible-ellipse calibration."""
import motmetrics as mm
import numpy as np
import pandas as pd
import pytest

from bayestrack.errors import BayestrackError
from bayestrack.eval import ellipse_coverage, evaluate_detections, evaluate_tracks
from bayestrack.models.tempering import POSITION_DOF, credible_radius2

FRAMES = 20
PEOPLE = 3


def make_gt():
    """Three people walking apart from each other (2 m between lanes)."""
    rows = []
    for f in range(FRAMES):
        for i in range(PEOPLE):
            rows.append({"frame": f, "id": i, "x": 0.5 + 0.1 * f, "y": 1.0 + 2.0 * i})
    return pd.DataFrame(rows)


def as_tracks(gt, rng, sigma=0.05):
    t = gt.copy()
    t["id"] = t["id"] + 10  # hypothesis ids need not equal the truth's
    t[["x", "y"]] += rng.normal(0.0, sigma, size=(len(t), 2))
    return t


def direct_motmetrics(gt, hyp, threshold, frames, ids=True):
    """The reference: py-motmetrics' own distance helper and accumulator."""
    acc = mm.MOTAccumulator(auto_id=False)
    fresh = 0
    for f in frames:
        g, h = gt[gt.frame == f], hyp[hyp.frame == f]
        d2 = mm.distances.norm2squared_matrix(g[["x", "y"]].to_numpy(), h[["x", "y"]].to_numpy(),
                                              max_d2=threshold ** 2)
        if d2.size == 0:
            d2 = np.empty((len(g), len(h)))
        if ids:
            oids, hids = g["id"].tolist(), h["id"].tolist()
        else:
            oids = [fresh + k for k in range(len(g))]       # new ids every frame
            hids = [fresh + k for k in range(len(h))]
            fresh += len(g) + len(h)
        acc.update(oids, hids, np.sqrt(d2), frameid=f)
    mh = mm.metrics.create()
    names = ["mota", "motp", "idf1", "num_switches", "num_false_positives", "num_misses",
             "precision", "recall"]
    s = mh.compute(acc, metrics=names, name="x")
    return {k: float(s[k].iloc[0]) for k in names}


def check_agrees(ours, ref, keys=("mota", "motp", "idf1", "num_switches",
                                  "num_false_positives", "num_misses", "precision", "recall")):
    for k in keys:
        assert ours[k] == pytest.approx(ref[k], abs=1e-12, nan_ok=True), k


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_only_motp_is_mean_euclidean_error(seed):
    gt = make_gt()
    tr = as_tracks(gt, np.random.default_rng(seed))
    m = evaluate_tracks(gt, tr, threshold=0.5)
    check_agrees(m, direct_motmetrics(gt, tr, 0.5, range(FRAMES)))
    err = np.hypot(gt["x"] - tr["x"], gt["y"] - tr["y"])
    assert m["motp"] == pytest.approx(err.mean(), rel=1e-12)   # metres, not squared
    assert m["mota"] == 1.0 and m["idf1"] == 1.0
    assert m["num_switches"] == m["num_false_positives"] == m["num_misses"] == 0
    assert "ellipse_coverage_50" not in m  # no covariance columns


@pytest.mark.parametrize("seed", [3, 4])
def test_missed_person(seed):
    gt = make_gt()
    tr = as_tracks(gt, np.random.default_rng(seed))
    tr = tr[~((tr.id == 12) & tr.frame.between(5, 14))]
    m = evaluate_tracks(gt, tr)
    check_agrees(m, direct_motmetrics(gt, tr, 0.5, range(FRAMES)))
    assert m["num_misses"] == 10 and m["num_false_positives"] == 0
    assert m["mota"] == pytest.approx(1 - 10 / 60)
    assert m["recall"] == pytest.approx(50 / 60)


@pytest.mark.parametrize("seed", [5, 6])
def test_identity_swap(seed):
    gt = make_gt()
    tr = as_tracks(gt, np.random.default_rng(seed))
    late = tr.frame >= 10
    a, b = late & (tr.id == 10), late & (tr.id == 11)
    tr.loc[a, "id"], tr.loc[b, "id"] = 11, 10
    m = evaluate_tracks(gt, tr)
    check_agrees(m, direct_motmetrics(gt, tr, 0.5, range(FRAMES)))
    assert m["num_switches"] == 2
    assert m["mota"] == pytest.approx(1 - 2 / 60)
    assert m["idf1"] < 1.0
    assert m["num_misses"] == m["num_false_positives"] == 0


@pytest.mark.parametrize("seed", [7, 8])
def test_false_alarm(seed):
    gt = make_gt()
    tr = as_tracks(gt, np.random.default_rng(seed))
    ghost = pd.DataFrame({"frame": range(5), "id": 99, "x": 5.0, "y": 0.0})
    tr = pd.concat([tr, ghost], ignore_index=True)
    m = evaluate_tracks(gt, tr)
    check_agrees(m, direct_motmetrics(gt, tr, 0.5, range(FRAMES)))
    assert m["num_false_positives"] == 5 and m["num_misses"] == 0
    assert m["precision"] == pytest.approx(60 / 65)


def test_threshold_gates_matches():
    gt = make_gt()
    tr = gt.copy()
    tr["x"] += 0.6
    far = evaluate_tracks(gt, tr, threshold=0.5)
    assert far["num_misses"] == 60 and far["num_false_positives"] == 60
    near = evaluate_tracks(gt, tr, threshold=0.7)
    assert near["mota"] == 1.0 and near["motp"] == pytest.approx(0.6)


def test_empty_frame_inside_the_range_is_penalised_outside_is_not():
    gt = make_gt()
    tr = gt[(gt.frame != 7) & gt.frame.between(2, 15)]
    m = evaluate_tracks(gt, tr)
    assert m["num_frames"] == 14                 # frames 2..15
    assert m["num_misses"] == PEOPLE             # frame 7: nothing reported
    # explicit frames: the recording's frames the result covers
    m2 = evaluate_tracks(gt, tr, frames=range(FRAMES))
    assert m2["num_misses"] == PEOPLE * (FRAMES - 13)


def test_detections_have_no_identities():
    rng = np.random.default_rng(11)
    gt = make_gt()
    det = as_tracks(gt, rng).drop(columns="id")
    det["score"] = 1.0
    det = det[~((det.frame == 3) & (det.y > 4))]   # one miss
    det = pd.concat([det, pd.DataFrame({"frame": [4], "x": [9.0], "y": [9.0],
                                        "score": [0.3]})], ignore_index=True)
    m = evaluate_detections(gt, det)
    ref = direct_motmetrics(gt, det.assign(id=0), 0.5, range(FRAMES), ids=False)
    check_agrees(m, ref, keys=("mota", "motp", "num_false_positives", "num_misses",
                               "precision", "recall"))
    assert m["num_misses"] == 1 and m["num_false_positives"] == 1
    assert m["mota"] == pytest.approx(1 - 2 / 60)
    assert "idf1" not in m and "num_switches" not in m


def test_bad_tables_raise():
    gt = make_gt()
    with pytest.raises(BayestrackError):
        evaluate_tracks(gt, gt.drop(columns="id"))
    with pytest.raises(BayestrackError):
        evaluate_tracks(gt, pd.concat([gt, gt.iloc[:1]]))
    with pytest.raises(BayestrackError):
        evaluate_tracks(gt, gt, threshold=0)


# -- calibration of the stated covariance ------------------------------------------

def _random_cov(rng, n):
    angle = rng.uniform(0, np.pi, n)
    sd = rng.uniform(0.02, 0.15, (n, 2))
    c, s = np.cos(angle), np.sin(angle)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    return R @ (sd[..., None] ** 2 * np.eye(2)) @ np.swapaxes(R, -1, -2)


def _errors(rng, cov, dof=POSITION_DOF):
    """Errors of covariance ``cov``: Student t of ``dof`` degrees of freedom (what a
    reported covariance stands for), Gaussian for ``dof = inf``."""
    z = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.standard_normal((len(cov), 2)))
    if np.isinf(dof):
        return z
    return z * np.sqrt((dof - 2) / rng.chisquare(dof, len(cov)))[:, None]


@pytest.mark.parametrize("dof", [POSITION_DOF, 3.0, np.inf])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_ellipse_coverage_matches_levels(seed, dof):
    """Errors drawn with the covariance and shape ``ellipse_coverage`` reads fall in
    its ellipses as often as the levels say; read with the Gaussian's quantile a
    t's errors do not, and read as a t a Gaussian's do not (the 50 % ellipses)."""
    rng = np.random.default_rng(seed)
    n = 4000
    cov = _random_cov(rng, n)
    err = _errors(rng, cov, dof)
    c = ellipse_coverage(err, cov, dof=dof)
    for q in (0.5, 0.9):
        assert abs(c[f"ellipse_coverage_{round(q * 100)}"] - q) < 4 * np.sqrt(q * (1 - q) / n)
    # a t's squared distances have a heavy tail: their mean converges slowly, and
    # with 4 degrees of freedom or fewer their variance is infinite
    if dof > 4:
        assert c["mean_nees"] == pytest.approx(2.0, abs=(4 if np.isinf(dof) else 20) * 2
                                               / np.sqrt(n))
    # negative controls: a covariance four times too small is overconfident; the
    # wrong shape misplaces the 50 % ellipse
    small = ellipse_coverage(err, cov / 4, dof=dof)
    assert small["ellipse_coverage_50"] < 0.5 - 10 * np.sqrt(0.25 / n)
    assert small["ellipse_coverage_90"] < 0.9 - 10 * np.sqrt(0.09 / n)
    other = ellipse_coverage(err, cov, dof=POSITION_DOF if np.isinf(dof) else np.inf)
    assert abs(other["ellipse_coverage_50"] - 0.5) > 8 * np.sqrt(0.25 / n), other


def test_credible_radius_is_the_f_quantile():
    """``credible_radius2`` against scipy's F(2, nu) quantile (``d2 nu / (2 (nu - 2))``
    of a t of covariance C follows it) and chi-square's as ``nu`` grows."""
    from scipy.stats import chi2, f

    for nu in (2.5, 3.0, POSITION_DOF, 30.0):
        for q in (0.1, 0.5, 0.9, 0.99):
            assert credible_radius2(q, nu) == pytest.approx(
                f.ppf(q, 2, nu) * 2 * (nu - 2) / nu, rel=1e-9)
    for q in (0.5, 0.9):
        assert credible_radius2(q, np.inf) == pytest.approx(chi2.ppf(q, 2), rel=1e-12)
        assert credible_radius2(q, 1e7) == pytest.approx(chi2.ppf(q, 2), rel=1e-5)
    with pytest.raises(ValueError, match="dof"):
        credible_radius2(0.5, 2.0)
    with pytest.raises(ValueError, match="level"):
        credible_radius2(1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_track_calibration_through_evaluate(seed):
    rng = np.random.default_rng(100 + seed)
    frames, people = 150, 4
    gt = pd.DataFrame([{"frame": f, "id": i, "x": 1.0 + 0.01 * f, "y": 1.5 * i}
                       for f in range(frames) for i in range(people)])
    cov = _random_cov(rng, len(gt))
    err = _errors(rng, cov)
    tr = gt.copy()
    tr[["x", "y"]] -= err
    tr["sxx"], tr["sxy"], tr["syy"] = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    m = evaluate_tracks(gt, tr, threshold=0.7)
    n = m["num_calibration_pairs"]
    assert n == len(gt)
    for q in (0.5, 0.9):
        assert abs(m[f"ellipse_coverage_{round(q * 100)}"] - q) < 4 * np.sqrt(q * (1 - q) / n)
    shrunk = tr.assign(sxx=tr.sxx / 4, sxy=tr.sxy / 4, syy=tr.syy / 4)
    bad = evaluate_tracks(gt, shrunk, threshold=0.7)
    assert bad["ellipse_coverage_90"] < 0.9 - 8 * np.sqrt(0.09 / n)


def test_degenerate_covariance_has_empty_ellipse():
    c = ellipse_coverage(np.array([[0.1, 0.0], [0.0, 0.0]]),
                         np.array([[[0.0, 0.0], [0.0, 0.0]], [[1.0, 1.0], [1.0, 1.0]]]))
    assert c["ellipse_coverage_50"] == 0.0 and c["ellipse_coverage_90"] == 0.0


def test_height_metrics_recall_by_band_and_error():
    """Recall per height band counts the true people of that band matched, and the
    height error is over the matched pairs; without heights in the truth nothing is
    reported."""
    from bayestrack.eval.heights import height_metrics

    gt = pd.DataFrame({"frame": [0, 0, 0, 0, 1, 1, 1, 1], "id": [1, 2, 3, 4] * 2,
                       "x": [0.0, 2.0, 4.0, 6.0] * 2, "y": [0.0] * 8,
                       "height": [1.2, 1.45, 1.75, 1.95] * 2})
    # the child (id 1) is missed in frame 1, the tall person in both; heights off by
    # +2 cm and -4 cm
    hyp = pd.DataFrame({"frame": [0, 0, 0, 1, 1], "id": [1, 2, 3, 2, 3],
                        "x": [0.05, 2.0, 4.1, 2.0, 4.0], "y": [0.0] * 5,
                        "height": [1.22, 1.47, 1.71, 1.47, 1.71]})
    m = height_metrics(gt, hyp, [0, 1], threshold=0.5)
    assert m["recall_height_lt_1.3"] == 0.5 and m["num_height_lt_1.3"] == 2
    assert m["recall_height_1.3_1.6"] == 1.0
    assert m["recall_height_1.6_1.9"] == 1.0
    assert m["recall_height_ge_1.9"] == 0.0
    assert m["height_error_median"] == pytest.approx(0.02)
    assert m["height_bias"] == pytest.approx((0.02 * 3 - 0.04 * 2) / 5)
    # a hypothesis beyond the gate is no match
    far = hyp.assign(x=hyp["x"] + 1.0)
    assert height_metrics(gt, far, [0, 1], threshold=0.5)["recall_height_1.3_1.6"] == 0.0
    assert height_metrics(gt.drop(columns="height"), hyp, [0, 1]) == {}
    full = evaluate_detections(gt, hyp.drop(columns="id"), threshold=0.5)
    assert full["recall_height_lt_1.3"] == 0.5 and "height_error_median" in full
