"""Plan-view maps, the Gaussian score and the furniture tests on hand-made clusters."""
import numpy as np
import pytest

from bayestrack.pointcloud.planview import (cluster_features, furniture_reason,
                                            gaussian_score, plan_view_maps)


def test_plan_view_maps_known_points():
    xy = np.array([[0.01, 0.01], [0.02, 0.05], [0.15, 0.01], [0.01, 0.25]])
    h = np.array([1.0, 1.5, 0.7, 0.2])
    area = np.array([0.1, 0.2, 0.3, 0.4])
    m = plan_view_maps(xy, h, area, 0.1)
    assert m.occupancy.shape == (2, 3)
    np.testing.assert_allclose(m.origin, [0.0, 0.0])
    np.testing.assert_allclose(m.occupancy, [[0.3, 0, 0.4], [0.3, 0, 0]])
    np.testing.assert_allclose(m.height, [[1.5, 0, 0.2], [0.7, 0, 0]])
    assert m.extent == pytest.approx((0.0, 0.2, 0.0, 0.3))


def test_gaussian_score():
    assert gaussian_score(0.55, 1.7, 0.55, 0.2, 1.7, 0.25) == pytest.approx(1.0)
    s = gaussian_score(0.75, 1.45, 0.55, 0.2, 1.7, 0.25)
    assert s == pytest.approx(np.exp(-1.0))  # one sigma off in both


def _silhouette(rng, width_at, top, n=600, thickness=0.0):
    """Points on the vertical plane y = 0 inside the outline ``|x| <= width_at(z)/2``."""
    pts = []
    while len(pts) < n:
        x, z = rng.uniform(-0.4, 0.4), rng.uniform(0.0, top)
        if abs(x) <= width_at(z) / 2:
            pts.append([x, rng.normal(0, thickness) if thickness else 0.0, z])
    return np.array(pts)


def _person_outline(z):
    return 0.22 if z > 1.5 else 0.45  # head over shoulders


def _features(pts):
    xy, h = pts[:, :2], pts[:, 2]
    maps = plan_view_maps(xy, h, np.full(len(pts), 1e-3), 0.06)
    return cluster_features(xy, h, maps, across=np.array([1.0, 0.0]))


@pytest.mark.parametrize("seed", range(3))
def test_furniture_tests_on_hand_made_clusters(seed):
    rng = np.random.default_rng(seed)
    # A person-like curved surface (half cylinder body, narrower head) passes.
    body = _silhouette(rng, _person_outline, 1.72)
    body[:, 1] = -np.sqrt(np.clip(0.2 ** 2 - body[:, 0] ** 2, 0, None))  # curved front
    f = _features(body)
    assert f.top_width_ratio < 0.6 and f.flat_top_area < 0.08
    assert furniture_reason(body, f, rng) is None
    assert 0.2 < f.plane_fraction < 0.7
    # A cardboard cut-out of the same person: right outline, but one plane.
    cutout = _silhouette(rng, _person_outline, 1.72, thickness=0.005)
    f = _features(cutout)
    assert f.top_width_ratio < 0.6
    assert furniture_reason(cutout, f, rng) == "plane"
    # A cabinet front: its top band is as wide as its middle.
    cabinet = _silhouette(rng, lambda z: 0.45, 1.7, thickness=0.005)
    assert furniture_reason(cabinet, _features(cabinet), rng) == "box top"
    # A table top seen from above: a large flat top.
    top = np.column_stack([rng.uniform(-0.4, 0.4, 500), rng.uniform(-0.3, 0.3, 500),
                           rng.normal(1.0, 0.005, 500)])
    assert furniture_reason(top, _features(top), rng) == "flat top"


@pytest.mark.parametrize("seed", range(3))
def test_extent_equals_numpys_percentiles_to_the_bit(seed):
    """The numba 5-95 % extent is numpy's ``percentile(values, [5, 95])`` span exactly
    (sizes where the 5 % and 95 % points fall on, below and above the half-way lerp),
    and ties, on several scales."""
    from bayestrack.pointcloud.planview import _extent

    rng = np.random.default_rng(seed)
    for n in list(range(2, 60)) + [97, 400, 1001]:
        values = rng.normal(rng.uniform(-5, 5), rng.uniform(1e-3, 3), n)
        if n % 3 == 0:
            values = np.round(values, 1)  # ties
        lo, hi = np.percentile(values, [5, 95])
        assert _extent(values) == float(hi - lo), n
    assert _extent(np.array([1.0])) == 0.0
