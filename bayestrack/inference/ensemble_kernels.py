"""The likelihood of many configurations in one call, for emcee's vectorised walkers.

emcee with ``vectorize=True`` asks for the log-probability of W walkers at once.
:class:`BatchLikelihood` packs the cameras once (a
:class:`~bayestrack.render.pack.CameraPack`) and keeps one set of z-buffers per
thread; :func:`batch_costs` hands the W configurations to the threads (``prange``),
each rendering its share with the existing full-render kernel
(:func:`~bayestrack.render.kernels.render_cost`), so a batch costs one Python call and
uses every core numba is allowed.  A thread's buffers persist between calls: the
kernel resets only what the previous configuration drew, as the single-configuration
:class:`~bayestrack.render.pack.SceneRenderer` does, and the costs are bit for bit
those of :meth:`~bayestrack.render.pack.SceneRenderer.set_people` (tested).
Deterministic, no random numbers.

The blocked sampler's walkers (:class:`WalkerScenes`) keep one renderer state each
instead: a walker's move of one person is priced by the renderer's incremental
:func:`~bayestrack.render.kernels.propose` against that walker's other people, with
its exact early rejection, and committed in place (:func:`block_sweep`, a half-sweep
of every person of several walkers in one call).
"""
from __future__ import annotations

import numpy as np
from numba import get_num_threads, njit, prange

from bayestrack.models.priors import person_prior_energy
from bayestrack.models.shape import shapes_for_heights
from bayestrack.render import kernels

__all__ = ["batch_costs", "BatchLikelihood", "SceneBuffers", "block_sweep", "reach_boxes",
           "WalkerScenes"]


@njit(cache=True, parallel=True)
def batch_costs(ray_xyz, basis, row_planes, centers, proj, dims, positions, shapes, obs,
                empty, weight, loss, kappa, ecost, t_positions, t_shapes, t_active,
                t_bboxes, t_depth, t_ids, t_pcost, t_drawn_rows, out):
    """Negative log-likelihood relative to the empty scene of W configurations of n
    people: ``positions`` (W, n, 2) and ``shapes`` (W, n, 3), into ``out`` (W,).

    The ``t_`` arrays are one set of renderer buffers per thread (leading axis T):
    slots (T, n, 2), (T, n, 3), (T, n), boxes (T, C, n, 4) and the pixel buffers
    (T, P) and ``drawn_rows`` (T, C, H, 2) of :func:`~bayestrack.render.kernels.render`,
    set to the empty scene of this observation before the first call.  Thread t takes
    configurations t, t + T, t + 2T, ..."""
    W = positions.shape[0]
    T = t_depth.shape[0]
    for t in prange(T):
        for w in range(t, W, T):
            t_positions[t] = positions[w]
            t_shapes[t] = shapes[w]
            out[w] = kernels.render_cost(ray_xyz, basis, row_planes, centers, proj, dims,
                                         t_positions[t], t_shapes[t], t_active[t],
                                         t_bboxes[t], obs, empty, weight, loss, kappa, ecost,
                                         t_depth[t], t_ids[t], t_pcost[t], t_drawn_rows[t])


def _bind_frame(target, model, obs) -> None:
    """Give ``target`` the frame's arrays as the render kernels take them (contiguous
    float64 observation, empty scene, weights; loss code and kappa) and the empty
    scene's per-pixel costs and total (``ecost``, ``empty_cost``)."""
    target.model = model
    target.pack = model.pack
    om = model.observation_model
    target.loss, target.kappa = om.loss_code, float(om.kappa())
    target.obs = np.ascontiguousarray(obs.obs, dtype=np.float64)
    target.empty = np.ascontiguousarray(obs.empty, dtype=np.float64)
    target.weight = np.ascontiguousarray(obs.weight, dtype=np.float64)
    target.ecost = np.zeros(model.pack.n_pixels)
    target.empty_cost = kernels.empty_costs(target.obs, target.empty, target.weight,
                                            target.loss, target.kappa, target.ecost)


class SceneBuffers:
    """Renderer buffers of many scenes of ``n`` people on one camera pack, one set per
    entry of a leading axis (a thread of :class:`BatchLikelihood`, a walker of
    :class:`WalkerScenes`): slots ``positions`` (L, m, 2), ``shapes`` (L, m, 3),
    ``active`` (L, m; the first ``n`` set), ``bboxes`` (L, C, m, 4) and the pixel
    buffers ``depth``, ``ids``, ``pcost`` (L, P) and ``drawn_rows`` (L, C, H, 2) of
    :func:`~bayestrack.render.kernels.render`, each set cleared to the empty scene
    (``m = max(n, 1)``).

    Parameters
    ----------
    pack : bayestrack.render.pack.CameraPack
        The cameras.
    n : int
        People per scene.
    lead : int
        Scenes (L).
    empty, ecost : np.ndarray
        (P,) the empty scene's depth and per-pixel costs (:func:`_bind_frame`).
    """

    def __init__(self, pack, n: int, lead: int, empty: np.ndarray, ecost: np.ndarray):
        P, C = pack.n_pixels, len(pack)
        H = max(c.height for c in pack.cameras)
        m = max(n, 1)
        self.positions = np.zeros((lead, m, 2))
        self.shapes = np.zeros((lead, m, 3))
        self.active = np.zeros((lead, m), dtype=np.bool_)
        self.active[:, :n] = True
        self.bboxes = np.zeros((lead, C, m, 4), dtype=np.int64)
        self.depth = np.zeros((lead, P))
        self.ids = np.full((lead, P), -1, dtype=np.int32)
        self.pcost = np.zeros((lead, P))
        self.drawn_rows = np.zeros((lead, C, H, 2), dtype=np.int64)
        for i in range(lead):
            kernels.clear(empty, ecost, self.depth[i], self.ids[i], self.pcost[i],
                          self.drawn_rows[i])

    def arrays(self) -> tuple:
        """The buffers in the kernels' order (``positions`` ... ``drawn_rows``)."""
        return (self.positions, self.shapes, self.active, self.bboxes, self.depth,
                self.ids, self.pcost, self.drawn_rows)


class BatchLikelihood:
    """Log-likelihoods of many configurations of ``n`` people on one observation.

    Parameters
    ----------
    model : SceneModel
        Its camera pack, person shape and observation model are used.
    obs : Observation
        The frame, prepared for ``model``.
    n : int
        People per configuration.
    threads : int, optional
        Buffer sets, at most numba's thread count (default: that count).
    """

    def __init__(self, model, obs, n: int, threads: int | None = None):
        _bind_frame(self, model, obs)
        self.n = n
        T = max(1, min(threads or get_num_threads(), get_num_threads()))
        self._buffers = SceneBuffers(self.pack, n, T, self.empty, self.ecost)

    def costs(self, states: np.ndarray) -> np.ndarray:
        """(W,) negative log-likelihoods relative to the empty scene of ``states``
        (W, n, 3) rows ``x, y, h`` (or (W, n, 2) positions: the model's shape)."""
        S = np.asarray(states, dtype=np.float64)
        W, n = S.shape[0], self.n
        S = S.reshape(W, n, -1)
        positions = np.ascontiguousarray(S[:, :, :2])
        if S.shape[2] == 3:
            shapes = shapes_for_heights(self.model.shape, S[:, :, 2].ravel()).reshape(W, n, 3)
        else:
            shapes = np.broadcast_to(shapes_for_heights(self.model.shape,
                                                        [self.model.shape.height]),
                                     (W, n, 3)).copy()
        out = np.empty(W)
        if n == 0:
            out[:] = 0.0
            return out
        p = self.pack
        batch_costs(p.ray_xyz, p.basis, p.row_planes, p.centers, p.proj, p.dims, positions,
                    np.ascontiguousarray(shapes), self.obs, self.empty, self.weight, self.loss,
                    self.kappa, self.ecost, *self._buffers.arrays(), out)
        return out

    def log_likelihoods(self, states: np.ndarray) -> np.ndarray:
        """(W,) :meth:`~bayestrack.models.SceneModel.log_likelihood` of each configuration."""
        return -(self.empty_cost + self.costs(states))


@njit(cache=True)
def tempered_person_energy(row, k, X, factors, prior_params, height_params):
    """The prior energy of the terms involving person ``k`` of ``X`` (n, d) were it at
    ``row`` (d,), tempered as its likelihood is: its own terms (box, height) divided by
    ``factors[k]``, each pair's distance term by the larger factor of the two (as a pixel
    both can cover is, :func:`~bayestrack.inference.ensemble.person_tempering`), so that
    the whole posterior, not the likelihood alone, is tempered, and its mode stays
    map's.  Built from :func:`~bayestrack.models.priors.person_prior_energy` (a pair's
    term is that of the person with the other alone, less its own terms)."""
    own = person_prior_energy(row, X[:0], prior_params, height_params)
    e = own / factors[k]
    # every pair, not only with a distance weight: a hard core is a pair term too
    # (person_prior_energy skips the pairs itself when neither is set)
    for j in range(X.shape[0]):
        if j != k:
            pair = person_prior_energy(row, X[j:j + 1], prior_params, height_params) - own
            if pair != 0.0:
                e += pair / max(factors[k], factors[j])
    return e


@njit(cache=True)
def tempered_prior_energy(X, factors, prior_params, height_params):
    """The tempered prior energy of a whole configuration ``X`` (n, d)
    (:func:`tempered_person_energy`: each person's own terms once, each pair once)."""
    e = 0.0
    empty = X[:0]
    for k in range(X.shape[0]):
        own = person_prior_energy(X[k], empty, prior_params, height_params)
        e += own / factors[k]
        for j in range(k + 1, X.shape[0]):
            pair = person_prior_energy(X[k], X[j:j + 1], prior_params, height_params) - own
            e += pair / max(factors[k], factors[j])
    return e


@njit(cache=True)
def block_sweep(ray_xyz, basis, row_planes, centers, proj, dims, walkers, proposals,
                new_shapes, log_factor, log_u, lo, hi, factors, prior_params, height_params,
                obs, empty, weight, loss, kappa, states, positions, shapes, active, bboxes,
                depth, ids, pcost, drawn_rows, row_sums, new_bboxes, regions, row_ranges,
                scratch_depth, scratch_ids, scratch_pcost, cost, prior_energy, accepted):
    """One Metropolis-within-Gibbs pass over the people of each walker in ``walkers``
    (indices into the per-walker states ``states`` (W, n, d) and renderer buffers
    ``positions`` (W, m, 2) ... ``drawn_rows`` (W, C, H, 2), and each walker's
    ``row_sums`` of :func:`~bayestrack.render.kernels.propose`).

    Person ``k`` of walker ``walkers[i]`` proposes ``proposals[i, k]`` (shape row
    ``new_shapes[i, k]``), refused outside ``[lo[k], hi[k]]``; the change of its prior
    terms tempered by ``factors`` (:func:`tempered_person_energy`, with the walker's
    other people as they are now) and the move's ``log_factor[i, k]`` with the uniform
    draw ``log_u[i, k]`` give the largest change of cost accepted, so
    :func:`~bayestrack.render.kernels.propose` re-renders only what the person covered
    or covers, against the walker's own other people, and stops early past it; an
    accepted move is committed (``cost`` (W,), ``prior_energy`` (W,) and ``accepted``
    (W, n) updated).  The
    scratch arrays are one renderer's.  Random numbers come in; none are drawn."""
    n = states.shape[1]
    d = states.shape[2]
    changed = np.zeros(1, dtype=np.int64)
    new_active = np.ones(1, dtype=np.bool_)
    xy = np.zeros((1, 2))
    for i in range(walkers.shape[0]):
        w = walkers[i]
        for k in range(n):
            q = proposals[i, k]
            inside = True
            for c in range(d):
                if not (lo[k, c] < q[c] < hi[k, c]):
                    inside = False
            if not inside:
                continue
            e_new = tempered_person_energy(q, k, states[w], factors, prior_params,
                                           height_params)
            if not np.isfinite(e_new):
                continue
            e_old = tempered_person_energy(states[w, k], k, states[w], factors, prior_params,
                                           height_params)
            limit = e_old - e_new + log_factor[i, k] - log_u[i, k]
            changed[0] = k
            xy[0, 0] = q[0]
            xy[0, 1] = q[1]
            sh = new_shapes[i, k:k + 1]
            delta = kernels.propose(ray_xyz, basis, row_planes, centers, proj, dims,
                                    positions[w], shapes[w], active[w], bboxes[w], changed, xy,
                                    new_active, sh, obs, empty, weight, loss, kappa, depth[w],
                                    ids[w], pcost[w], row_sums[w], new_bboxes, regions,
                                    row_ranges, scratch_depth, scratch_ids, scratch_pcost,
                                    limit)
            if delta < limit:
                kernels.commit(dims, positions[w], shapes[w], active[w], bboxes[w], changed,
                               xy, new_active, sh, new_bboxes, regions, row_ranges, loss,
                               depth[w], ids[w], pcost[w], row_sums[w], scratch_depth,
                               scratch_ids, scratch_pcost, drawn_rows[w])
                for c in range(d):
                    states[w, k, c] = q[c]
                cost[w] += delta
                prior_energy[w] += e_new - e_old
                accepted[w, k] += 1


@njit(cache=True)
def reach_boxes(proj, dims, centers_xy, reach, shapes, out):
    """(C, n, 4) inclusive pixel boxes each person can cover while it stays within
    ``reach[k]`` metres (in x and in y) of ``centers_xy[k]`` with shape row
    ``shapes[k]`` (the tallest it may take): the person's box with its radius grown by
    the reach (:func:`~bayestrack.render.kernels.person_bbox` boxes the body's corners,
    so this boxes every position of the square)."""
    for ci in range(dims.shape[0]):
        for k in range(centers_xy.shape[0]):
            rr = max(shapes[k, 0], shapes[k, 2]) + reach[k]
            kernels.person_bbox(proj, dims, ci, centers_xy[k, 0], centers_xy[k, 1], rr,
                                shapes[k, 1], shapes[k, 2], out[ci, k])


class WalkerScenes:
    """One renderer state (z-buffer, ids, boxes) per walker, each walker a whole
    configuration of ``n`` people, for person-by-person (blocked) updates priced
    incrementally: a walker's move of one person re-renders only the pixels that
    person covered or covers (:func:`~bayestrack.render.kernels.propose`).  The buffers
    are a :class:`SceneBuffers` with one set per walker (``buffers``).

    Parameters
    ----------
    model : SceneModel
        Its camera pack and person shape are used.
    obs : Observation
        The frame, prepared for ``model`` (its weights as the walkers should see them).
    states : np.ndarray
        (W, n, d) initial walkers, rows ``x, y`` and, with d = 3, ``h`` (else the
        shape's height).
    factors : np.ndarray, optional
        (n,) each person's tempering of its prior terms, as its likelihood's
        (:func:`~bayestrack.inference.ensemble.person_tempering`; default: none).
    """

    def __init__(self, model, obs, states: np.ndarray, factors: np.ndarray | None = None):
        S = np.array(states, dtype=np.float64)
        W, n, d = S.shape
        #: (W, n, d) the walkers as they are
        self.states = S
        #: (W, n) accepted moves of each walker's people
        self.accepted = np.zeros((W, n), dtype=np.int64)
        #: (n,) each person's tempering of its prior terms (:func:`tempered_person_energy`)
        self.factors = np.ones(n) if factors is None else \
            np.ascontiguousarray(factors, dtype=np.float64).reshape(n)
        self.prior_params = model.prior_params()
        _bind_frame(self, model, obs)
        pack = self.pack
        P, C = pack.n_pixels, len(pack)
        H = max(c.height for c in pack.cameras)
        m = max(n, 1)
        self.buffers = b = SceneBuffers(pack, n, W, self.empty, self.ecost)
        b.positions[:, :n] = S[:, :, :2]
        b.shapes[:] = model.shape.as_array(m)[None]
        if d == 3:
            b.shapes[:, :n] = self.shapes_for(S[:, :, 2].ravel()).reshape(W, n, 3)
        self._new_bboxes = np.zeros((C, m, 4), dtype=np.int64)
        self._regions = np.zeros((C, 4), dtype=np.int64)
        self._row_ranges = np.zeros((C, H, 2), dtype=np.int64)
        self._scratch = (np.zeros(P), np.full(P, -1, dtype=np.int32), np.zeros(P))
        # Each walker's rows' prefix sums of its robust costs (kernels.propose), out of
        # date until a proposal needs them; the Gaussian loss reads none.
        size = kernels.row_sums_size(pack.dims) if self.loss != kernels.LOSS_GAUSSIAN else 1
        self._row_sums = np.zeros((W, size))
        #: (W,) each walker's negative log-likelihood relative to the empty scene
        self.cost = np.empty(W)
        #: (W,) each walker's tempered prior energy (:func:`tempered_prior_energy`)
        self.prior_energy = np.array([tempered_prior_energy(S[w], self.factors,
                                                            *self.prior_params)
                                      for w in range(W)])
        p = pack
        for w in range(W):
            self.cost[w] = kernels.render_cost(
                p.ray_xyz, p.basis, p.row_planes, p.centers, p.proj, p.dims,
                b.positions[w], b.shapes[w], b.active[w], b.bboxes[w], self.obs,
                self.empty, self.weight, self.loss, self.kappa, self.ecost, b.depth[w],
                b.ids[w], b.pcost[w], b.drawn_rows[w])

    def shapes_for(self, heights) -> np.ndarray:
        """Shape rows (k, 3) of people of ``heights`` (k,)."""
        return shapes_for_heights(self.model.shape, np.asarray(heights, dtype=np.float64))

    def sweep(self, walkers: np.ndarray, proposals: np.ndarray, log_factor: np.ndarray,
              log_u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """:func:`block_sweep` of ``walkers`` (k,): every person of each proposes its row
        of ``proposals`` (k, n, d) in turn; ``states``, ``cost`` and ``accepted`` follow.

        Parameters
        ----------
        walkers : np.ndarray
            (k,) walker indices.
        proposals : np.ndarray
            (k, n, d) proposed rows (``x, y`` and, with d = 3, ``h``).
        log_factor : np.ndarray
            (k, n) the moves' log proposal ratios.
        log_u : np.ndarray
            (k, n) logs of the uniform draws.
        lo, hi : np.ndarray
            (n, d) the bounds of each person's rows.
        """
        q = np.ascontiguousarray(proposals, dtype=np.float64)
        k, n, d = q.shape
        if d == 3:
            new_shapes = self.shapes_for(q[:, :, 2].ravel()).reshape(k, n, 3)
        else:
            new_shapes = np.broadcast_to(self.buffers.shapes[0, :n], (k, n, 3))
        p = self.pack
        block_sweep(p.ray_xyz, p.basis, p.row_planes, p.centers, p.proj, p.dims,
                    np.ascontiguousarray(walkers, dtype=np.int64), q,
                    np.ascontiguousarray(new_shapes), np.ascontiguousarray(log_factor),
                    np.ascontiguousarray(log_u), np.ascontiguousarray(lo, dtype=np.float64),
                    np.ascontiguousarray(hi, dtype=np.float64), self.factors,
                    *self.prior_params, self.obs, self.empty, self.weight, self.loss,
                    self.kappa, self.states, *self.buffers.arrays(), self._row_sums,
                    self._new_bboxes, self._regions, self._row_ranges, *self._scratch,
                    self.cost, self.prior_energy, self.accepted)
