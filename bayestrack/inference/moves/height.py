"""Heights in the reversible-jump state (issue 19): the data-driven proposal of a new
person's height, and the random walk of one person's height."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from bayestrack.inference.moves.base import Move, MoveContext, Proposal, pick_person
from bayestrack.models.occupancy import HeightMap
from bayestrack.models.priors import HeightPrior, height_log_pdf, prior_height

__all__ = ["HeightProposal", "HeightWalk", "height_components", "height_log_density",
           "height_slots", "proposal_heights"]


class HeightProposal:
    """The height of a person proposed at ground point u (a birth, a relocation): with
    weight ``data_weight``, the data part, otherwise the height prior.  The data part
    is ``N(top(u), sd)``, with ``top`` the plan-view height of the frame's foreground
    there (:class:`~bayestrack.models.occupancy.HeightMap`, or any object with
    ``at(xy)``; ``nan`` where nothing is seen), and, with a share ``local_share`` of
    its weight and a ``HeightMap`` that keeps its cells' own tops (``cells``), an
    equal mixture of ``N(t_c, sd)`` over the own tops ``t_c`` of the cells within the
    map's reach of u.  The prior part keeps the density positive over the prior's
    whole support, so that every person can die; where nothing is seen it is all
    there is.

    Why the cells' own tops: ``top`` is the highest point within a head's reach
    (0.15 m, two cells of 0.1 m), so beside a taller person it is theirs.  On the
    realistic crowds (10 people, seed 6) a 1.09 m child 0.62 m from the nearest
    person had ``top`` within 0.1 m of their height at none of the ground points
    within 0.1 m of them (1.47 m at their own), their own cells at about half; at 12
    people (seed 1) a 1.15 m child beside an adult, worth +930 nats, was never born
    again in two of four chains that had lost them (the measurements above
    :data:`~bayestrack.inference.rjmcmc.RJMCMC_MODEL`).

    ``top`` and the cells depend on the frame only, never on a chain's state, so
    ``log_density`` is the density of the draw in both directions of a move.

    Parameters
    ----------
    top : HeightMap or object
        The plan-view height (anything with ``at(xy)``).
    prior : bayestrack.models.priors.HeightPrior
        The height prior.
    sd : float, optional
        Spread of the data part's components, metres.
    data_weight : float, optional
        Weight of the data part, in [0, 1).
    local_share : float, optional
        Share of the data part on the cells' own tops, in [0, 1].
    """

    def __init__(self, top, prior: HeightPrior, sd: float = 0.05, data_weight: float = 0.8,
                 local_share: float = 0.0):
        if not sd > 0 or not 0 <= data_weight < 1 or not 0 <= local_share <= 1:
            raise ValueError("HeightProposal needs sd > 0, 0 <= data_weight < 1 and "
                             "0 <= local_share <= 1")
        self.top = top
        self.prior = prior
        self.sd = float(sd)
        self.data_weight = float(data_weight)
        self.local_share = float(local_share)
        self._params = prior.params()
        self._args = None
        if not isinstance(top, HeightMap):
            return
        # Where no camera sees above a cell's top (HeightMap.cut) it is a bound, not
        # a height: the data part there is the prior above it (its mean and sd), not
        # N(top, sd).  On bench_rjmcmc's reference scene 2-5 of 10 people have their
        # crown outside every image; births there were drawn near the cut, and only
        # 0.03 m height steps took a chain on to the heights the prior favours.
        # The cells' own tops likewise (HeightMap.cells_cut): births of a person
        # leaving the view at oak-topview's frame 276 drew a 0.94 m person wholly in
        # the image from them.
        centre, spread = self._bounded(top.top, top.cut)
        cells, cell_spread = (np.zeros((0, 0)), np.zeros((0, 0))) \
            if top.cells is None or self.local_share == 0 else \
            self._bounded(top.cells, top.cells_cut)
        self._args = (centre, spread, float(top.area.xmin), float(top.area.ymin),
                      float(top.cell), self.sd, self.data_weight, self._params, cells,
                      int(top.reach), self.local_share, cell_spread)

    def _bounded(self, heights, cut) -> tuple[np.ndarray, np.ndarray]:
        """A grid of heights as the data part's centres and spreads: the prior above
        a height where it is a bound (``cut``); the spreads (0, 0), ``sd``
        everywhere, where none is."""
        centre = np.ascontiguousarray(heights, dtype=np.float64)
        if cut is None or not np.any(cut):
            return centre, np.zeros((0, 0))
        centre = centre.copy()
        spread = np.full(centre.shape, self.sd)
        mean, above_sd = self.prior.above(centre[cut])
        centre[cut], spread[cut] = mean, np.maximum(above_sd, self.sd)
        return centre, spread

    def _components(self, xy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The data part's components at ``xy`` (n, 2): centres, spreads and weights,
        (n, k) each (:func:`height_components`)."""
        xy = np.ascontiguousarray(np.asarray(xy, float).reshape(-1, 2))
        if self._args is None:
            m = np.ascontiguousarray(self.top.at(xy), dtype=np.float64).reshape(-1, 1)
            return m, np.full(m.shape, self.sd), np.where(np.isfinite(m), self.data_weight, 0.0)
        k = height_slots(self._args)
        m, sd, w = np.empty((len(xy), k)), np.empty((len(xy), k)), np.empty((len(xy), k))
        height_components(self._args, xy, m, sd, w)
        return m, sd, w

    def kernel_args(self) -> tuple | None:
        """This proposal for jitted code (the chain kernel's births, deaths and
        relocations): the centres' grid, the spreads' grid ((0, 0): ``sd``
        everywhere), the grids' corner and cell, ``sd``, the data weight, the prior's
        parameters, the cells' own tops ((0, 0): none), the reach in cells, the local
        share and the cells' spreads ((0, 0): ``sd``), turned into components by :func:`height_components` and drawn
        and priced by :func:`proposal_heights` and :func:`height_log_density` as
        :meth:`draw` and :meth:`log_density` do; ``None`` when ``top`` is not a
        :class:`~bayestrack.models.occupancy.HeightMap`.

        Returns
        -------
        tuple or None
            The arguments.
        """
        return self._args

    def centre(self, xy: np.ndarray) -> np.ndarray:
        """The data part's first centre (n,) at each ground point of ``xy`` (n, 2): the
        top of the foreground there, the prior's mean above it where no camera sees
        above it, ``nan`` where nothing is seen."""
        m, _, w = self._components(xy)
        return np.where(w.sum(axis=1) > 0, m[:, 0], np.nan)

    def sample(self, rng: np.random.Generator, xy: np.ndarray) -> np.ndarray:
        """One height (n,) per ground point of ``xy`` (n, 2)."""
        return self.draw(rng, xy)[0]

    def draw(self, rng: np.random.Generator, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heights (n,) drawn at the ground points ``xy`` (n, 2), as :meth:`sample`,
        and their :meth:`log_density` (n,): a birth needs both, and the plan-view
        lookup is then made once.

        Parameters
        ----------
        rng : numpy.random.Generator
            The draws' source.
        xy : numpy.ndarray
            (n, 2) ground points.

        Returns
        -------
        tuple of numpy.ndarray
            The heights and their log densities.
        """
        m, sd, w = self._components(xy)
        n = len(m)
        h, log_q = np.empty(n), np.empty(n)
        if proposal_heights(m, sd, w, rng.random((3, n)), rng.standard_normal((2, n)),
                            self._params, h):
            self.prior.redraw_rejected(rng, h)
        height_log_density(h, m, sd, w, self.data_weight, self._params, log_q)
        return h, log_q

    def log_density(self, h: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """log density (n,) of heights ``h`` (n,) proposed at ``xy`` (n, 2)."""
        h = np.ascontiguousarray(h, dtype=np.float64).reshape(-1)
        out = np.empty(len(h))
        height_log_density(h, *self._components(xy), self.data_weight, self._params, out)
        return out


@njit(cache=True, nogil=True)
def height_slots(height):
    """The data part's components per point of :meth:`HeightProposal.kernel_args`
    ``height``: the top, and one per cell within the reach when it keeps cells."""
    if height[8].size == 0:
        return 1
    side = 2 * height[9] + 1
    return 1 + side * side


@njit(cache=True, nogil=True)
def height_components(height, xy, centres, sd, weights):
    """The data part of :class:`HeightProposal` (its :meth:`~HeightProposal.
    kernel_args` ``height``) at the ground points ``xy`` (n, 2), into ``centres``,
    ``sd`` and ``weights`` (n, :func:`height_slots`): component 0 the top (the prior
    above it where it is cut), weight ``data_weight`` less the local share, then the
    cells within the reach with an own top (the prior above it where that is cut),
    the local share split equally among them
    (the top takes it all where there are none); weight 0 where nothing is seen or
    past the cells found.  One definition for Python and the chain kernel.
    """
    top, spread, xmin, ymin, cell = height[0], height[1], height[2], height[3], height[4]
    data_weight, cells, reach, share = height[6], height[8], height[9], height[10]
    cell_spread = height[11]
    ny, nx = top.shape
    k_all = centres.shape[1]
    for k in range(xy.shape[0]):
        for j in range(k_all):
            centres[k, j], sd[k, j], weights[k, j] = np.nan, height[5], 0.0
        ix = math.floor((xy[k, 0] - xmin) / cell)
        iy = math.floor((xy[k, 1] - ymin) / cell)
        if not (0 <= ix < nx and 0 <= iy < ny) or not math.isfinite(top[iy, ix]):
            continue
        centres[k, 0] = top[iy, ix]
        if spread.size > 0:
            sd[k, 0] = spread[iy, ix]
        found = 0
        if cells.size > 0:
            for dy in range(-reach, reach + 1):
                for dx in range(-reach, reach + 1):
                    cy, cx = iy + dy, ix + dx
                    if 0 <= cx < nx and 0 <= cy < ny and math.isfinite(cells[cy, cx]):
                        found += 1
                        centres[k, found] = cells[cy, cx]
                        if cell_spread.size > 0:
                            sd[k, found] = cell_spread[cy, cx]
        if found == 0:
            weights[k, 0] = data_weight
            continue
        weights[k, 0] = data_weight * (1.0 - share)
        for j in range(1, found + 1):
            weights[k, j] = data_weight * share / found


@njit(cache=True, nogil=True)
def proposal_heights(centres, sd, weights, u, z, prior_params, out):
    """``out[k]``: ``N(centres[k, j], sd[k, j])`` with probability ``weights[k, j]``,
    else (``u[0, k]`` past the weights' sum) a prior draw (:func:`prior_height`,
    ``nan`` when rejected); returns how many were rejected.  ``u`` (3, n) uniforms,
    ``z`` (2, n) normals: the component is chosen by ``u[0, k]``, so that a proposal
    of one component draws as the single Gaussian did.
    :meth:`HeightProposal.draw` and the chain kernel's births and relocations draw
    with it.

    Parameters
    ----------
    centres, sd, weights : numpy.ndarray
        (n, k) the data part's components (:func:`height_components`).
    u, z : numpy.ndarray
        (3, n) uniforms and (2, n) standard normals.
    prior_params : numpy.ndarray
        The height prior's :meth:`~bayestrack.models.priors.HeightPrior.params`.
    out : numpy.ndarray
        (n,) receives the heights.

    Returns
    -------
    int
        The heights rejected (``nan``).
    """
    missing = 0
    for k in range(out.shape[0]):
        pick = -1
        cum = 0.0
        for j in range(centres.shape[1]):
            if weights[k, j] > 0:
                cum += weights[k, j]
                if u[0, k] < cum:
                    pick = j
                    break
        if pick >= 0:
            out[k] = centres[k, pick] + sd[k, pick] * z[0, k]
        else:
            out[k] = prior_height(u[1, k], u[2, k], z[1, k], prior_params)
            missing += math.isnan(out[k])
    return missing


@njit(cache=True, nogil=True)
def height_log_density(h, centres, sd, weights, data_weight, prior_params, out):
    """``out[k]``: log of ``sum_j weights[k, j] N(h[k]; centres[k, j], sd[k, j]) +
    (1 - data_weight) prior(h[k])``, the prior alone where no weight is positive
    (nothing seen; :meth:`HeightProposal.log_density`; the chain kernel's births,
    deaths and relocations price their heights with it).  Jitted: every birth, death
    and relocation asks for one or two heights, where Python's scalar maths cost
    ~30 us a call.

    Parameters
    ----------
    h : numpy.ndarray
        (n,) heights.
    centres, sd, weights : numpy.ndarray
        (n, k) the data part's components (:func:`height_components`), weights
        summing to ``data_weight`` or 0.
    data_weight : float
        The data part's weight.
    prior_params : numpy.ndarray
        The height prior's :meth:`~bayestrack.models.priors.HeightPrior.params`.
    out : numpy.ndarray
        (n,) receives the log densities.
    """
    log_1w = math.log1p(-data_weight)
    terms = np.empty(centres.shape[1] + 1)
    for k in range(h.shape[0]):
        prior = height_log_pdf(h[k], prior_params)[0]
        m = 0
        for j in range(centres.shape[1]):
            if weights[k, j] > 0:
                z = (h[k] - centres[k, j]) / sd[k, j]
                terms[m] = math.log(weights[k, j]) - 0.5 * z * z \
                    - 0.5 * math.log(2.0 * math.pi) - math.log(sd[k, j])
                m += 1
        if m == 0:
            out[k] = prior
            continue
        terms[m] = log_1w + prior
        m += 1
        hi = terms[0]
        for j in range(1, m):
            hi = max(hi, terms[j])
        if hi == -np.inf:
            out[k] = hi
            continue
        acc = 0.0
        for j in range(m):
            acc += math.exp(terms[j] - hi)
        out[k] = hi + math.log(acc)


@dataclass
class HeightWalk(Move):
    """A Gaussian step of ``sd`` metres of one uniformly chosen person's height:
    symmetric, so the proposal ratio is 1.  Impossible in a chain without heights.

    Parameters
    ----------
    sd : float, optional
        Step, metres.
    """

    sd: float = 0.03
    kinds = ("height",)

    def get_proposal(self, ctx: MoveContext) -> Proposal:
        r = ctx.renderer
        if ctx.heights is None:
            return Proposal.impossible("height")
        k = pick_person(r, ctx.rng)
        if k is None:
            return Proposal.impossible("height")
        h = r.height_of(k) + self.sd * ctx.rng.standard_normal()
        return Proposal("height", np.array([k]), r.positions[k:k + 1].copy(),
                        np.array([True]), 0.0, new_h=np.array([h]))
