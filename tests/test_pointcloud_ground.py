"""Planes: least squares, prior-guided RANSAC and the height/tilt prior pose."""
import numpy as np
import pytest

from bayestrack.pointcloud.ground import Plane, fit_plane, height_tilt_pose, ransac_plane


def _random_plane(rng):
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    return Plane(n, rng.uniform(-2, 2))


def _points_on(plane, rng, n, noise):
    # Two directions spanning the plane.
    a = np.cross(plane.normal, [1.0, 0, 0] if abs(plane.normal[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(plane.normal, a)
    uv = rng.uniform(-3, 3, size=(n, 2))
    p0 = -plane.offset * plane.normal
    return (p0 + uv[:, :1] * a + uv[:, 1:] * b
            + rng.normal(0, noise, size=(n, 1)) * plane.normal)


@pytest.mark.parametrize("seed", range(5))
def test_fit_plane_exact(seed):
    rng = np.random.default_rng(seed)
    plane = _random_plane(rng)
    fit = fit_plane(_points_on(plane, rng, 50, 0.0), orient=plane.normal)
    np.testing.assert_allclose(fit.normal, plane.normal, atol=1e-9)
    assert fit.offset == pytest.approx(plane.offset, abs=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_ransac_recovers_plane_under_outliers(seed):
    rng = np.random.default_rng(seed)
    plane = _random_plane(rng)
    on = _points_on(plane, rng, 600, 0.005)
    off = rng.uniform(-4, 4, size=(400, 3))  # 40 % outliers
    pts = np.concatenate([on, off])
    fit, inliers = ransac_plane(pts, 0.02, rng=seed, iterations=200)
    if fit.normal @ plane.normal < 0:
        fit = Plane(-fit.normal, -fit.offset)
    assert np.degrees(fit.angle_to(plane)) < 1.0
    assert fit.offset == pytest.approx(plane.offset, abs=0.01)
    assert inliers[:600].mean() > 0.95
    # Outliers near the plane by chance are inliers too, but few.
    assert inliers[600:].mean() < 0.05


@pytest.mark.parametrize("seed", range(6))
def test_prior_picks_the_floor_over_a_bigger_wall(seed):
    rng = np.random.default_rng(seed)
    floor = Plane([0, 0, 1], 0.0)
    wall = Plane([0, 1, 0], -3.0)  # y = 3, more points than the floor
    wall_pts = _points_on(wall, rng, 1800, 0.01)
    wall_pts = wall_pts[wall_pts[:, 2] > 0][:900]  # standing on the floor
    pts = np.concatenate([_points_on(floor, rng, 300, 0.01), wall_pts])
    free, _ = ransac_plane(pts, 0.03, rng=seed)
    assert abs(free.normal[1]) > 0.99  # unconstrained: the wall wins
    # The prior is 5 degrees and 10 cm off: the refit still finds the true floor.
    tilt = np.radians(5)
    prior = Plane([0, np.sin(tilt), np.cos(tilt)], 0.1)
    fit, inliers = ransac_plane(pts, 0.03, rng=seed, iterations=300, prior=prior,
                                max_angle=np.radians(10), max_offset=0.3)
    assert np.degrees(fit.angle_to(floor)) < 1.0
    assert abs(fit.offset) < 0.01
    assert inliers[:300].mean() > 0.9 and inliers[300:].mean() < 0.05


def test_ransac_without_admissible_candidate():
    rng = np.random.default_rng(0)
    wall = _points_on(Plane([0, 1, 0], -3.0), rng, 200, 0.0)
    fit, inliers = ransac_plane(wall, 0.03, rng=0, prior=Plane([0, 0, 1], 0.0),
                                max_angle=np.radians(10), max_offset=0.3)
    assert fit is None and not inliers.any()


def test_plane_transform_and_projection():
    rng = np.random.default_rng(3)
    plane = _random_plane(rng)
    pts = rng.normal(size=(10, 3))
    a = rng.normal(size=3)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    moved = plane.transformed(R, a)
    np.testing.assert_allclose(moved.distance(pts @ R.T + a), plane.distance(pts), atol=1e-12)
    np.testing.assert_allclose(plane.distance(plane.project(pts)), 0, atol=1e-12)


@pytest.mark.parametrize("height,tilt", [(1.27, 0.0), (1.0, 0.3), (3.0, 0.9)])
def test_height_tilt_pose(height, tilt):
    R, t = height_tilt_pose(height, tilt)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    center = -R.T @ t
    np.testing.assert_allclose(center, [0, 0, height], atol=1e-12)
    axis = R[2]  # optical axis in world coordinates
    assert np.arcsin(-axis[2]) == pytest.approx(tilt)
    assert axis[1] > 0 and R[0] @ [0, 0, 1] == pytest.approx(0.0)  # forward +y, no roll
    # Image "down" has a downward world component.
    assert R[1][2] < 0


@pytest.mark.parametrize("seed", range(3))
def test_inlier_counts_equal_the_vectorised_form(seed):
    """RANSAC's per-hypothesis inlier counts (numba, one pass per plane) are numpy's
    ``(abs(P @ N.T + offsets) <= threshold).sum(axis=0)``, points on the threshold
    included; the hypotheses' normals are numpy's cross products normalised, to the bit."""
    from bayestrack.pointcloud.ground import _hypotheses, _inlier_counts

    rng = np.random.default_rng(seed)
    P = rng.normal(0, 1.0, (500, 3))
    N = rng.normal(size=(40, 3))
    N /= np.linalg.norm(N, axis=1)[:, None]
    offsets = rng.normal(0, 0.02, 40)
    # Points exactly on plane 0's threshold: on the axis it is parallel to, at 0.03.
    N[0] = [0.0, 0.0, 1.0]
    P[:20, 2] = 0.03 - offsets[0]
    counts = _inlier_counts(P, N, offsets, 0.03)
    assert np.array_equal(counts, (np.abs(P @ N.T + offsets) <= 0.03).sum(axis=0))
    assert counts[0] >= 20 and counts.min() < counts.max()
    idx = rng.integers(0, len(P), size=(50, 3))
    idx[0] = [3, 3, 4]  # a degenerate triple
    a, b = P[idx[:, 1]] - P[idx[:, 0]], P[idx[:, 2]] - P[idx[:, 0]]
    cross = np.cross(a, b)
    norms = np.linalg.norm(cross, axis=1)
    normals, ok = _hypotheses(P, idx)
    assert np.array_equal(ok, norms > 1e-9) and not ok[0]
    assert np.array_equal(normals[ok], cross[ok] / norms[ok, None])
    pts = rng.normal(size=(300, 3))
    plane, inliers = ransac_plane(pts, 0.5, rng=seed, iterations=30)
    assert plane is not None and inliers.any()
