"""Planes: least-squares fit and RANSAC guided by a prior plane (ground, ceiling).

A plane is ``n . p + d = 0`` with unit normal ``n``; ``n . p + d`` is the signed
distance of ``p``, positive on the side ``n`` points to (above the ground when ``n``
points up).  The ground prior comes from the rig (the world ground is z = 0) or from
the camera height and tilt; RANSAC refits it every frame but only accepts planes whose
normal is within ``max_angle`` of the prior's and whose offset is within
``max_offset`` of it, so a moving or shaking camera is followed while a wall or a
table top cannot be taken for the floor.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from bayestrack.random import as_generator

__all__ = ["Plane", "fit_plane", "ransac_plane", "height_tilt_pose"]


@dataclass(frozen=True)
class Plane:
    """``normal . p + offset = 0``, ``normal`` a unit 3-vector.

    Parameters
    ----------
    normal : numpy.ndarray, shape (3,)
        Unit normal.
    offset : float
        Offset, metres.
    """

    normal: np.ndarray
    offset: float

    def __post_init__(self):
        n = np.asarray(self.normal, dtype=np.float64).reshape(3)
        # np.linalg.norm's own arithmetic for a vector, without its overhead.
        norm = float(np.sqrt(n.dot(n)))
        if not norm > 0:
            raise ValueError("plane normal must be non-zero")
        object.__setattr__(self, "normal", n / norm)
        object.__setattr__(self, "offset", float(self.offset) / norm)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distances of ``points`` (..., 3)."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset

    def project(self, points: np.ndarray) -> np.ndarray:
        """Orthogonal projections of ``points`` (..., 3) onto the plane."""
        pts = np.asarray(points, dtype=np.float64)
        return pts - self.distance(pts)[..., None] * self.normal

    def angle_to(self, other: "Plane") -> float:
        """Angle in radians between the two normals (orientation included)."""
        return float(np.arccos(np.clip(self.normal @ other.normal, -1.0, 1.0)))

    def transformed(self, R: np.ndarray, t: np.ndarray) -> "Plane":
        """The same plane in the frame ``q = R p + t``."""
        n = np.asarray(R, dtype=np.float64) @ self.normal
        return Plane(n, self.offset - n @ np.asarray(t, dtype=np.float64))

    def as_array(self) -> np.ndarray:
        """``[a, b, c, d]`` as PCL writes plane coefficients."""
        return np.append(self.normal, self.offset)


def fit_plane(points: np.ndarray, orient: np.ndarray | None = None) -> Plane:
    """Total-least-squares plane through ``points`` (N >= 3, 3): the normal is the
    direction of least variance.  ``orient`` picks the sign of the normal (the one
    with a non-negative dot product with it).

    Parameters
    ----------
    points : array_like, shape (N, 3)
        At least three points.
    orient : array_like, shape (3,), optional
        Direction the normal should face.

    Returns
    -------
    Plane
        The plane.

    Raises
    ------
    ValueError
        If there are fewer than three points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 3:
        raise ValueError(f"need at least 3 points to fit a plane, got {len(pts)}")
    c = pts.mean(axis=0)
    # Eigen-decomposition of the 3x3 scatter is much cheaper than an SVD of N x 3.
    _, vecs = np.linalg.eigh((pts - c).T @ (pts - c))
    n = vecs[:, 0]
    if orient is not None and n @ orient < 0:
        n = -n
    return Plane(n, -n @ c)


@njit(cache=True)
def _inlier_counts(points, normals, offsets, threshold):
    """Per plane j, how many points have ``|points . normals[j] + offsets[j]| <=
    threshold``, in one pass per plane without the (N, M) product.  The dot products
    are ``(x a + y b) + z c``: numpy's BLAS product may round them in another order
    (with fused multiply-adds), which can change a count only for a point within a
    rounding error (~1e-16 m) of the threshold."""
    n = points.shape[0]
    m = normals.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    zs = np.empty(n)
    for i in range(n):
        xs[i] = points[i, 0]
        ys[i] = points[i, 1]
        zs[i] = points[i, 2]
    counts = np.zeros(m, dtype=np.int64)
    for j in range(m):
        a, b, c, d = normals[j, 0], normals[j, 1], normals[j, 2], offsets[j]
        cnt = 0
        for i in range(n):
            if abs(xs[i] * a + ys[i] * b + zs[i] * c + d) <= threshold:
                cnt += 1
        counts[j] = cnt
    return counts


@njit(cache=True)
def _hypotheses(points, idx):
    """Unit normals of the planes through the point triples ``idx`` (M, 3) and whether
    each is one (the triple not collinear): numpy's cross product, ``np.linalg.norm``
    (``sqrt((x^2 + y^2) + z^2)``) and division, element by element, so the normals are
    the same to the bit; its dozen calls on a hundred triples cost more than the
    arithmetic.  A degenerate triple's normal is left unnormalised."""
    m = idx.shape[0]
    normals = np.empty((m, 3))
    ok = np.empty(m, dtype=np.bool_)
    for h in range(m):
        i0, i1, i2 = idx[h, 0], idx[h, 1], idx[h, 2]
        ax = points[i1, 0] - points[i0, 0]
        ay = points[i1, 1] - points[i0, 1]
        az = points[i1, 2] - points[i0, 2]
        bx = points[i2, 0] - points[i0, 0]
        by = points[i2, 1] - points[i0, 1]
        bz = points[i2, 2] - points[i0, 2]
        nx = ay * bz - az * by
        ny = az * bx - ax * bz
        nz = ax * by - ay * bx
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        ok[h] = norm > 1e-9
        if ok[h]:
            nx /= norm
            ny /= norm
            nz /= norm
        normals[h, 0] = nx
        normals[h, 1] = ny
        normals[h, 2] = nz
    return normals, ok


def ransac_plane(points: np.ndarray, threshold: float, rng=None, iterations: int = 100,
                 prior: Plane | None = None, max_angle: float = np.pi,
                 max_offset: float = np.inf, max_score_points: int = 4000
                 ) -> tuple[Plane | None, np.ndarray]:
    """RANSAC plane with inlier distance ``threshold``, optionally constrained by a prior.

    Candidate planes through three random points are oriented like ``prior`` and kept
    only if their normal is within ``max_angle`` (radians) of the prior's and their
    offset within ``max_offset`` (metres) of it.  The best candidate (most inliers,
    counted on at most ``max_score_points`` random points for speed) is refitted by
    least squares on all its inliers; the refit replaces it if it still satisfies the
    constraints.  Returns ``(plane, inlier mask)``, or ``(None, all False)`` when no
    admissible candidate exists.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        The points.
    threshold : float
        Inlier distance, metres.
    rng : numpy.random.Generator or int or None, optional
        The hypotheses' generator.
    iterations : int, optional
        Number of hypotheses.
    prior : Plane, optional
        The expected plane.
    max_angle, max_offset : float, optional
        Largest departure from ``prior`` (radians, metres).
    max_score_points : int, optional
        Points scoring the hypotheses.

    Returns
    -------
    plane : Plane or None
        The plane.
    inliers : numpy.ndarray of bool, shape (N,)
        Its inliers.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    none = np.zeros(n, dtype=bool)
    if n < 3:
        return None, none
    rng = as_generator(rng)
    idx = rng.integers(0, n, size=(iterations, 3))
    pts = np.ascontiguousarray(pts)
    normals, ok = _hypotheses(pts, idx)
    p0 = pts[idx[:, 0]]
    if prior is not None:
        flip = normals @ prior.normal < 0
        normals[flip] *= -1
    offsets = -np.einsum("ij,ij->i", normals, p0)
    if prior is not None:
        ok &= normals @ prior.normal >= np.cos(max_angle)
        ok &= np.abs(offsets - prior.offset) <= max_offset
    if not ok.any():
        return None, none
    normals, offsets = normals[ok], offsets[ok]
    score_pts = pts if n <= max_score_points else pts[rng.choice(n, max_score_points,
                                                                 replace=False)]
    counts = _inlier_counts(np.ascontiguousarray(score_pts), np.ascontiguousarray(normals),
                            offsets, float(threshold))
    best = int(np.argmax(counts))
    plane = Plane(normals[best], offsets[best])
    inliers = np.abs(plane.distance(pts)) <= threshold
    if inliers.sum() >= 3:
        refit = fit_plane(pts[inliers], orient=plane.normal)
        if _admissible(refit, prior, max_angle, max_offset):
            refit_inliers = np.abs(refit.distance(pts)) <= threshold
            if refit_inliers.sum() >= inliers.sum():
                plane, inliers = refit, refit_inliers
    return plane, inliers


def _admissible(plane: Plane, prior: Plane | None, max_angle: float, max_offset: float
                ) -> bool:
    if prior is None:
        return True
    return (plane.normal @ prior.normal >= np.cos(max_angle)
            and abs(plane.offset - prior.offset) <= max_offset)


def height_tilt_pose(height: float, tilt: float) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``(R, t)`` of a camera ``height`` metres above the ground,
    its optical axis pitched down by ``tilt`` radians, looking along world +y with no
    roll; the world origin is on the ground under the camera.  This is the prior when
    a camera is not calibrated (a robot's known mounting).

    Parameters
    ----------
    height : float
        Camera height, metres.
    tilt : float
        Downward pitch, radians.

    Returns
    -------
    R : numpy.ndarray, shape (3, 3)
        World-to-camera rotation.
    t : numpy.ndarray, shape (3,)
        World-to-camera translation.
    """
    c, s = np.cos(tilt), np.sin(tilt)
    # Camera axes in world coordinates: x right, y down, z forward (pitched down).
    x_axis = np.array([1.0, 0.0, 0.0])
    z_axis = np.array([0.0, c, -s])
    y_axis = np.cross(z_axis, x_axis)
    R = np.stack([x_axis, y_axis, z_axis])
    center = np.array([0.0, 0.0, float(height)])
    return R, -R @ center
