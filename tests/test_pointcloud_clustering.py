"""Flat-kernel mean shift against scikit-learn and the Epanechnikov density."""
import numpy as np
import pytest
from sklearn.cluster import MeanShift

from bayestrack.pointcloud.clustering import bin_seeds, mean_shift


def _blobs(rng, k=5, n=150, spread=0.12, clutter=60):
    centres = rng.uniform(-3, 3, size=(k, 2))
    pts = [c + spread * rng.standard_normal((n, 2)) for c in centres]
    pts.append(rng.uniform(-4, 4, size=(clutter, 2)))
    return np.concatenate(pts)


@pytest.mark.parametrize("seed", range(5))
def test_modes_and_labels_agree_with_sklearn(seed):
    rng = np.random.default_rng(seed)
    X = _blobs(rng)
    bw = rng.uniform(0.3, 0.7)
    seeds = bin_seeds(X, bw, min_bin_freq=1)
    ref = MeanShift(bandwidth=bw, seeds=seeds).fit(X)
    ours = mean_shift(X, bw, seeds=seeds)
    assert ours.modes.shape == ref.cluster_centers_.shape
    np.testing.assert_allclose(ours.modes, ref.cluster_centers_, atol=1e-9)
    np.testing.assert_array_equal(ours.labels, ref.labels_)


@pytest.mark.parametrize("seed", range(3))
def test_bin_seeding_agrees_with_sklearn(seed):
    rng = np.random.default_rng(10 + seed)
    X = _blobs(rng, clutter=0)
    ref = MeanShift(bandwidth=0.5, bin_seeding=True, min_bin_freq=3).fit(X)
    ours = mean_shift(X, 0.5, min_bin_freq=3)
    # scikit-learn's bin seeds are float32, so fixed points agree to float32 precision.
    assert ours.modes.shape == ref.cluster_centers_.shape
    np.testing.assert_allclose(ours.modes, ref.cluster_centers_, atol=1e-5)


@pytest.mark.parametrize("seed", range(4))
def test_bin_seeds_are_the_bins_numpy_counts(seed):
    """The numba bin seeds are the bins ``np.unique`` counts at least ``min_bin_freq``
    points in, in its (row-sorted) order, to the bit; points half-way between bin
    centres round to even, as ``np.round`` does."""
    rng = np.random.default_rng(seed)
    X = _blobs(rng, spread=0.3)
    X[:40] = np.round(X[:40] * 4) / 4 + 0.125  # half-way for bins of 0.25
    for bw, freq in ((0.25, 1), (0.25, 3), (0.5, 2)):
        b = np.round(X / bw)
        cells, counts = np.unique(b, axis=0, return_counts=True)
        expected = cells[counts >= freq] * bw
        ours = bin_seeds(X, bw, freq)
        assert np.array_equal(ours, expected)
        assert 0 < len(ours) < len(X)
    assert bin_seeds(np.empty((0, 2)), 0.25).shape == (0, 2)


def _epanechnikov_density(X, x, h):
    r2 = np.sum((X - x) ** 2, axis=-1) / h ** 2
    return np.sum(np.clip(1 - r2, 0, None), axis=-1)


@pytest.mark.parametrize("seed", range(3))
def test_modes_are_maxima_of_the_epanechnikov_density(seed):
    rng = np.random.default_rng(20 + seed)
    X = _blobs(rng, k=3, n=300, clutter=0)
    h = 0.4
    res = mean_shift(X, h)
    offsets = 0.05 * np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 16,
                                                                             endpoint=False)])
    strong = res.modes[res.support >= 100]
    assert len(strong) == 3
    for m in strong:
        f0 = _epanechnikov_density(X, m, h)
        around = np.array([_epanechnikov_density(X, m + o, h) for o in offsets])
        assert np.all(around <= f0 + 1e-9)


def test_max_label_distance_and_empty_input():
    X = np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05], [5.0, 5.0]])
    res = mean_shift(X, 0.2, max_label_distance=0.5)
    assert len(res.modes) == 2
    res2 = mean_shift(X, 0.2, min_bin_freq=2, max_label_distance=0.5)
    assert len(res2.modes) == 1 and res2.labels[3] == -1
    empty = mean_shift(np.empty((0, 2)), 0.2)
    assert empty.modes.shape == (0, 2) and empty.labels.shape == (0,)
    with pytest.raises(ValueError):
        mean_shift(X, 0.0)


@pytest.mark.parametrize("seed", range(4))
def test_labels_with_a_cut_equal_the_kdtree_labelling(seed):
    """The direct nearest-mode scan gives the k-d tree's labels (the implementation it
    replaced), the distance cut included, and the cut does leave points out."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(20 + seed)
    X = _blobs(rng)
    ours = mean_shift(X, 0.4, min_bin_freq=3, max_label_distance=0.25)
    dist, ref = cKDTree(ours.modes).query(X, k=1)
    ref[dist > 0.25] = -1
    np.testing.assert_array_equal(ours.labels, ref)
    assert (ref == -1).any() and (ref >= 0).any()
