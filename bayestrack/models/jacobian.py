"""The Jacobian of the scene model's residuals, and the Gauss-Newton normal equations.

:meth:`SceneModel.residuals` stacks the residuals of every measured pixel (in flat
pixel order) and then the prior terms (box residuals, two per person, then one per
pair for the distance prior).  :func:`scene_jacobian` returns ``dr/dX`` in that row
order as a sparse matrix, with columns ``x_0, y_0, x_1, y_1, ...``; the pixel rows come
from the OpenDR-style derivative of :mod:`bayestrack.render.gradient`, the prior rows
are exact.  Optimisers use :func:`normal_equations` instead, which accumulates
``J^T J`` and ``J^T r`` in the kernel without forming ``J``.
"""
from __future__ import annotations

import weakref

import numpy as np
from numba import njit
from scipy import sparse

from bayestrack.models.priors import box_residuals, distance_residuals
from bayestrack.models.shape import height_slopes
from bayestrack.render import gradient
from bayestrack.render.pack import SceneRenderer

__all__ = ["prior_jacobian", "prior_normal_equations", "pixel_normal_equations",
           "camera_normal_equations", "slot_normal_equations", "normal_equations", "scene_jacobian"]


def _prior_scales(model) -> tuple[float, float]:
    scale = model.observation_model.energy_scale
    return np.sqrt(2 * model.prior.alpha / scale), np.sqrt(2 * model.prior.beta / scale)


def has_heights(X) -> bool:
    """Whether ``X`` is a state with heights, (n, 3) rows ``x, y, h``."""
    X = np.asarray(X)
    return X.ndim == 2 and X.shape[1] == 3


def prior_jacobian(model, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The prior residuals of :meth:`SceneModel.prior_residuals` and their exact
    Jacobian (n_prior, 2n); for a state with heights (n, 3), (n_prior, 3n) with the
    height prior's rows last and columns ``x_0, y_0, h_0, x_1, ...``.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The scene model (its area and prior).
    X : array_like, shape (n, 2) or (n, 3)
        Positions, or states with heights, metres.

    Returns
    -------
    r : numpy.ndarray, shape (n_prior,)
        The prior residuals.
    J : numpy.ndarray, shape (n_prior, 2n) or (n_prior, 3n)
        Their Jacobian.
    """
    n, d, sa, sb, rb, db, rd, i, j, grad, rh, dr = _prior_terms(model, X)
    heights = d == 3
    J = np.zeros((2 * n + len(rd) + len(rh), d * n))
    xy_cols = (d * np.arange(n)[:, None] + np.arange(2)).ravel()
    J[np.arange(2 * n), xy_cols] = sa * db
    rows = 2 * n + np.arange(len(rd))
    for c in range(2):
        J[rows, d * i + c] = sb * grad[:, c]
        J[rows, d * j + c] = -sb * grad[:, c]
    if heights:
        J[2 * n + len(rd) + np.arange(n), 3 * np.arange(n) + 2] = dr
    return np.concatenate([sa * rb, sb * rd, rh]), J


def prior_normal_equations(model, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """``J^T J``, ``J^T r`` and ``0.5 |r|^2`` of the prior residuals.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The scene model.
    X : array_like, shape (n, 2) or (n, 3)
        Positions, or states with heights.

    Returns
    -------
    JtJ : numpy.ndarray
        ``J^T J``.
    Jtr : numpy.ndarray
        ``J^T r``.
    cost : float
        ``0.5 |r|^2``.
    """
    n, d, sa, sb, rb, db, rd, i, j, grad, rh, dr = _prior_terms(model, X)
    JtJ = np.zeros((d * n, d * n))
    Jtr = np.zeros(d * n)
    cost = _prior_normal(rb, db, rd, np.ascontiguousarray(i, dtype=np.int64),
                         np.ascontiguousarray(j, dtype=np.int64), grad,
                         np.ascontiguousarray(rh, dtype=np.float64),
                         np.ascontiguousarray(dr, dtype=np.float64), float(sa), float(sb), d,
                         JtJ, Jtr)
    return JtJ, Jtr, cost


def _prior_terms(model, X):
    """The prior's residuals and derivatives at ``X`` that :func:`prior_jacobian` and
    :func:`prior_normal_equations` assemble: ``n, d`` (2, or 3 with heights), the
    scales ``sa, sb``, the box's ``rb, db``, the pairs' ``rd, i, j, grad`` and the
    heights' ``rh, dr`` (empty without heights)."""
    heights = has_heights(X)
    A = np.asarray(X, dtype=np.float64)
    P = np.ascontiguousarray(A[:, :2]) if heights else A.reshape(-1, 2)
    sa, sb = _prior_scales(model)
    rb, db = box_residuals(P, model.area)
    rd, i, j, grad = distance_residuals(P, model.prior.delta)
    rh, dr = model.prior.height.residuals(A[:, 2]) if heights else (np.zeros(0), np.zeros(0))
    return len(P), 3 if heights else 2, sa, sb, rb, db, rd, i, j, grad, rh, dr


@njit(cache=True)
def _prior_normal(rb, db, rd, pi, pj, grad, rh, dr, sa, sb, d, JtJ, Jtr):
    """:func:`prior_normal_equations` from the residuals and derivatives of
    :func:`prior_jacobian`'s rows, summed term by term into ``JtJ`` and ``Jtr``
    (each box row touches one column, each pair ``pi[q], pj[q]`` its two people's,
    each height one):
    the dense ``J^T J`` of a (3n + pairs, 3n) matrix cost ~0.3 ms of numpy calls a
    round of the person solver, 5 % of a warm frame; the sums are the same up to
    rounding.  Returns ``0.5 |r|^2``."""
    n = rb.shape[0] // 2
    cost = 0.0
    for k in range(n):
        for c in range(2):
            jb = sa * db[2 * k + c]
            rr = sa * rb[2 * k + c]
            JtJ[d * k + c, d * k + c] += jb * jb
            Jtr[d * k + c] += jb * rr
            cost += rr * rr
    for q in range(rd.shape[0]):
        i, j = pi[q], pj[q]
        rr = sb * rd[q]
        cost += rr * rr
        if rr != 0.0 or grad[q, 0] != 0.0 or grad[q, 1] != 0.0:
            for a in range(2):
                ga = sb * grad[q, a]
                Jtr[d * i + a] += ga * rr
                Jtr[d * j + a] -= ga * rr
                for b in range(2):
                    gg = ga * (sb * grad[q, b])
                    JtJ[d * i + a, d * i + b] += gg
                    JtJ[d * j + a, d * j + b] += gg
                    JtJ[d * i + a, d * j + b] -= gg
                    JtJ[d * j + a, d * i + b] -= gg
    for k in range(rh.shape[0]):
        JtJ[3 * k + 2, 3 * k + 2] += dr[k] * dr[k]
        Jtr[3 * k + 2] += dr[k] * rh[k]
        cost += rh[k] * rh[k]
    return 0.5 * cost


def _kernel_args(renderer: SceneRenderer, weight: np.ndarray | None = None):
    p = renderer.pack
    weight = renderer.weight if weight is None else np.ascontiguousarray(weight, np.float64)
    return (p.rays, p.basis, p.centers, p.proj, p.dims, renderer.positions, renderer.shapes,
            renderer.active, renderer.bboxes, renderer.obs, weight, renderer.depth,
            renderer.ids, renderer.loss, renderer.kappa)


def _height_args(renderer: SceneRenderer, heights: bool) -> tuple:
    return (bool(heights), *height_slopes(renderer.base))


# Per renderer, the kernels' visited-pixel stamps and the last generation used: a new
# generation per call marks pixels without clearing the array.
_STAMPS: "weakref.WeakKeyDictionary[SceneRenderer, list]" = weakref.WeakKeyDictionary()


def _stamp(renderer: SceneRenderer) -> tuple[np.ndarray, int]:
    entry = _STAMPS.get(renderer)
    if entry is None or len(entry[0]) != renderer.pack.n_pixels or entry[1] >= 2 ** 31 - 2:
        entry = _STAMPS[renderer] = [np.zeros(renderer.pack.n_pixels, dtype=np.int32), 0]
    entry[1] += 1
    return entry[0], entry[1]


def pixel_normal_equations(renderer: SceneRenderer, edge_scale: float = 1.0,
                           heights: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``J^T J`` (2n, 2n) and ``J^T r`` (2n) of the pixel residuals of the renderer's
    committed configuration, over its active slots in slot order; ``edge_scale``
    scales the silhouette terms of ``J^T J`` (see
    :func:`bayestrack.render.gradient.normal_equations`).  With ``heights``, (3n, 3n)
    and (3n) with each person's height as its third column.

    Parameters
    ----------
    renderer : bayestrack.render.SceneRenderer
        The renderer, with a committed configuration and an observation.
    edge_scale : float, optional
        Scale of the silhouette terms of ``J^T J``.
    heights : bool, optional
        Include each person's height as a third column.

    Returns
    -------
    JtJ : numpy.ndarray, shape (2n, 2n) or (3n, 3n)
        ``J^T J`` over the active slots.
    Jtr : numpy.ndarray, shape (2n,) or (3n,)
        ``J^T r``.
    """
    m = renderer.capacity
    d = 3 if heights else 2
    JtJ = np.zeros((d * m, d * m))
    Jtr = np.zeros(d * m)
    gradient.normal_equations(*_kernel_args(renderer), float(edge_scale), *_stamp(renderer),
                              JtJ, Jtr, *_height_args(renderer, heights))
    cols = _active_columns(renderer, d)
    return JtJ[np.ix_(cols, cols)], Jtr[cols]


def camera_normal_equations(renderer: SceneRenderer, edge_scale: float = 1.0,
                            heights: bool = False,
                            weight: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pixel_normal_equations` of each camera's pixels alone, (C, 2n, 2n) and
    (C, 2n) (3n with ``heights``); their sum over cameras is the whole one.

    One pass over the pixels in all: the kernel is called once per camera with that
    camera's rows of the pack (its pixels keep their flat indices), so it visits
    each camera's pixels only, in the order it visits them for everyone, and every
    sum is the one the whole pass accumulates for that camera, bit for bit (a pixel's
    Jacobian row involves only its own camera).

    Parameters
    ----------
    renderer : bayestrack.render.SceneRenderer
        The renderer, with a committed configuration and an observation.
    edge_scale : float, optional
        Scale of the silhouette terms of ``J^T J``.
    heights : bool, optional
        Include each person's height as a third column.
    weight : numpy.ndarray, optional
        (P,) per-pixel likelihood weights to use instead of the renderer's.

    Returns
    -------
    JtJ : numpy.ndarray, shape (C, 2n, 2n) or (C, 3n, 3n)
        Each camera's ``J^T J`` over the active slots.
    Jtr : numpy.ndarray, shape (C, 2n) or (C, 3n)
        Each camera's ``J^T r``.
    """
    m = renderer.capacity
    d = 3 if heights else 2
    C = len(renderer.pack)
    JtJ = np.zeros((C, d * m, d * m))
    Jtr = np.zeros((C, d * m))
    args = _kernel_args(renderer, weight)
    rays, basis, centers, proj, dims = args[:5]
    bboxes = args[8]
    tail = _height_args(renderer, heights)
    for c in range(C):
        one = slice(c, c + 1)
        gradient.normal_equations(rays, basis[one], centers[one], proj[one], dims[one],
                                  *args[5:8], bboxes[one], *args[9:], float(edge_scale),
                                  *_stamp(renderer), JtJ[c], Jtr[c], *tail)
    cols = _active_columns(renderer, d)
    return JtJ[:, cols[:, None], cols[None, :]], Jtr[:, cols]


def slot_normal_equations(renderer: SceneRenderer, visit: np.ndarray, edge_scale: float = 1.0,
                          heights: bool = False, by_camera: bool = False):
    """``J^T J`` (2m, 2m) and ``J^T r`` (2m) over all ``m`` slots of the renderer
    (slot k's x, y at 2k, 2k+1; with ``heights`` (3m, 3m), x, y, h at 3k .. 3k + 2),
    from the pixels of the slots with ``visit`` (m,) set only: the rows and columns of
    those slots are exact, the rest incomplete (see
    :func:`bayestrack.render.gradient.block_normal_equations`).

    Parameters
    ----------
    renderer : bayestrack.render.SceneRenderer
        The renderer, with a committed configuration and an observation.
    visit : array_like of bool, shape (m,)
        The slots whose pixels are visited.
    edge_scale : float, optional
        Scale of the silhouette terms of ``J^T J``.
    heights : bool, optional
        Include each slot's height as a third column.
    by_camera : bool, optional
        Also return each camera's part of each slot's diagonal block (what
        :func:`camera_normal_equations` gives on its diagonal, in the same pass).

    Returns
    -------
    JtJ : numpy.ndarray, shape (2m, 2m) or (3m, 3m)
        ``J^T J`` over all slots.
    Jtr : numpy.ndarray, shape (2m,) or (3m,)
        ``J^T r``.
    views : numpy.ndarray, shape (C, m, d, d)
        With ``by_camera``: each camera's part of each slot's diagonal block, exact
        for the visited slots (d = 3 with ``heights``, else 2).
    """
    m = renderer.capacity
    d = 3 if heights else 2
    JtJ = np.zeros((d * m, d * m))
    Jtr = np.zeros(d * m)
    views = np.zeros((len(renderer.pack), m, d, d) if by_camera else (0, 0, 0, 0))
    args = _kernel_args(renderer)
    gradient.block_normal_equations(*args[:8], np.ascontiguousarray(visit, dtype=np.bool_),
                                    *args[8:], float(edge_scale), *_stamp(renderer), JtJ, Jtr,
                                    views, *_height_args(renderer, heights))
    return (JtJ, Jtr, views) if by_camera else (JtJ, Jtr)


def _active_columns(renderer: SceneRenderer, d: int = 2) -> np.ndarray:
    slots = np.flatnonzero(renderer.active)
    return (d * slots[:, None] + np.arange(d)).ravel()


def normal_equations(model, renderer: SceneRenderer, X: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, float]:
    """Render ``X`` with ``renderer`` (set to the frame) and return ``J^T J``, ``J^T r``
    and the cost ``0.5 |r|^2`` relative to the empty scene (negative log-likelihood
    plus prior energy, in log-probability units) of the full residual vector.  ``X``
    (n, 2) positions or (n, 3) states with heights (columns as :func:`prior_jacobian`).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The scene model.
    renderer : bayestrack.render.SceneRenderer
        A renderer set to the frame's observation.
    X : array_like, shape (n, 2) or (n, 3)
        Positions, or states with heights.

    Returns
    -------
    JtJ : numpy.ndarray
        ``J^T J`` of pixel and prior residuals.
    Jtr : numpy.ndarray
        ``J^T r``.
    cost : float
        ``0.5 |r|^2``, relative to the empty scene.
    """
    heights = has_heights(X)
    X = np.asarray(X, dtype=np.float64) if heights else \
        np.asarray(X, dtype=np.float64).reshape(-1, 2)
    cost = model.show(renderer, X)
    H, g = pixel_normal_equations(renderer, heights=heights)
    Hp, gp, cp = prior_normal_equations(model, X)
    return H + Hp, g + gp, cost + cp


def scene_jacobian(model, X: np.ndarray, frame) -> sparse.csr_matrix:
    """``dr/dX`` of :meth:`SceneModel.residuals` (rows: measured pixels, then prior
    terms; columns ``x_0, y_0, ...``), sparse.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The scene model.
    X : array_like, shape (n, 2) or (n, 3)
        Positions, or states with heights.
    frame : int
        The frame.

    Returns
    -------
    scipy.sparse.csr_matrix
        The Jacobian, (n_pixels + n_prior, 2n) or (..., 3n).
    """
    X = model._as_state(X) if has_heights(X) else model._as_positions(X)
    heights = has_heights(X)
    d = 3 if heights else 2
    obs = model.frame(frame)
    renderer = model.renderer(obs, capacity=max(len(X), model.prior.max_people))
    model.show(renderer, X)
    args = (*_kernel_args(renderer), *_stamp(renderer))
    cap = 0
    for ci in range(len(renderer.pack)):
        b = renderer.bboxes[ci][renderer.active]
        cap += int(np.sum(np.maximum(b[:, 1] - b[:, 0] + 3, 0) * np.maximum(b[:, 3] - b[:, 2] + 3, 0)))
    pix = np.empty(5 * d * cap, dtype=np.int64)
    col = np.empty(5 * d * cap, dtype=np.int64)
    val = np.empty(5 * d * cap)
    n = gradient.jacobian_entries(*args, pix, col, val, *_height_args(renderer, heights))
    valid = obs.weight > 0
    row_of = np.cumsum(valid) - 1
    n_pix = int(np.count_nonzero(valid))
    # slots are 0..n-1 after set_people, so kernel columns are already X's columns
    rp, Jp = prior_jacobian(model, X)
    Jpix = sparse.coo_matrix((val[:n], (row_of[pix[:n]], col[:n])), shape=(n_pix, d * len(X)))
    return sparse.vstack([Jpix, sparse.csr_matrix(Jp)]).tocsr()
