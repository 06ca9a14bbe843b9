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

__all__ = ["HeightProposal", "HeightWalk", "height_log_density", "proposal_heights"]

class HeightProposal:
    """The height of a person proposed at ground point u (a birth, a relocation): with
    weight ``data_weight``, ``N(top(u), sd)`` with ``top`` the plan-view height of the
    frame's foreground there (:class:`~bayestrack.models.occupancy.HeightMap`, or any
    object with ``at(xy)``; ``nan`` where nothing is seen), otherwise the height prior.
    The prior part keeps the density positive over the prior's whole support, so
    that every person can die; where nothing is seen it is all there is.

    ``top`` depends on the frame only, never on a chain's state, so ``log_density``
    is the density of the draw in both directions of a move.

    Parameters
    ----------
    top : HeightMap or object
        The plan-view height (anything with ``at(xy)``).
    prior : bayestrack.models.priors.HeightPrior
        The height prior.
    sd : float, optional
        Spread of the data part, metres.
    data_weight : float, optional
        Weight of the data part, in [0, 1).
    """

    def __init__(self, top, prior: HeightPrior, sd: float = 0.05, data_weight: float = 0.8):
        if not sd > 0 or not 0 <= data_weight < 1:
            raise ValueError("HeightProposal needs sd > 0 and 0 <= data_weight < 1")
        self.top = top
        self.prior = prior
        self.sd = float(sd)
        self.data_weight = float(data_weight)
        self._params = prior.params()
        # Where no camera sees above a cell's top (HeightMap.cut) it is a bound, not
        # a height: the data part there is the prior above it (its mean and sd), not
        # N(top, sd).  On bench_rjmcmc's reference scene 2-5 of 10 people have their
        # crown outside every image; births there were drawn near the cut, and only
        # 0.03 m height steps took a chain on to the heights the prior favours.
        self._centre_map, self._spread_map = top, None
        cut = getattr(top, "cut", None)
        if cut is not None and np.any(cut):
            centre = np.array(top.top, dtype=np.float64)
            spread = np.full(centre.shape, self.sd)
            mean, above_sd = prior.above(centre[cut])
            centre[cut], spread[cut] = mean, np.maximum(above_sd, self.sd)
            self._centre_map = HeightMap(top.area, top.cell, centre)
            self._spread_map = HeightMap(top.area, top.cell, spread)

    def _centres(self, xy) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(xy, float).reshape(-1, 2)
        m = np.ascontiguousarray(self._centre_map.at(xy), dtype=np.float64)
        if self._spread_map is None:
            return m, np.full(len(m), self.sd)
        return m, np.ascontiguousarray(self._spread_map.at(xy), dtype=np.float64)

    def kernel_args(self) -> tuple | None:
        """This proposal's density for jitted code (the chain kernel's deaths): the
        centres' grid, the spreads' grid ((0, 0): ``sd`` everywhere), the grids' corner
        and cell, ``sd``, the data weight and the prior's parameters, looked up by
        :func:`~bayestrack.models.occupancy.cells_at` and priced by
        :func:`height_log_density` as :meth:`log_density` does; ``None`` when ``top`` is
        not a :class:`~bayestrack.models.occupancy.HeightMap`.

        Returns
        -------
        tuple or None
            The arguments.
        """
        centre, spread = self._centre_map, self._spread_map
        if type(centre) is not HeightMap:
            return None
        spread = np.zeros((0, 0)) if spread is None else \
            np.ascontiguousarray(spread.top, dtype=np.float64)
        return (np.ascontiguousarray(centre.top, dtype=np.float64), spread,
                float(centre.area.xmin), float(centre.area.ymin), float(centre.cell), self.sd,
                self.data_weight, self._params)

    def centre(self, xy: np.ndarray) -> np.ndarray:
        """The data part's centre (n,) at each ground point of ``xy`` (n, 2): the top
        of the foreground there, the prior's mean above it where no camera sees above
        it, ``nan`` where nothing is seen."""
        return self._centres(xy)[0]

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
        m, sd = self._centres(xy)
        n = len(m)
        h, log_q = np.empty(n), np.empty(n)
        if proposal_heights(m, rng.random((3, n)), rng.standard_normal((2, n)), sd,
                             self.data_weight, self._params, h):
            self.prior.redraw_rejected(rng, h)
        height_log_density(h, m, sd, self.data_weight, self._params, log_q)
        return h, log_q

    def log_density(self, h: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """log density (n,) of heights ``h`` (n,) proposed at ``xy`` (n, 2)."""
        h = np.ascontiguousarray(h, dtype=np.float64).reshape(-1)
        out = np.empty(len(h))
        height_log_density(h, *self._centres(xy), self.data_weight, self._params, out)
        return out


@njit(cache=True, nogil=True)
def proposal_heights(centres, u, z, sd, data_weight, prior_params, out):
    """``out[k]``: ``N(centres[k], sd[k])`` with probability ``data_weight`` where the
    centre is known, else a prior draw (:func:`prior_height`, ``nan`` when rejected);
    returns how many were rejected.  ``u`` (3, n) uniforms, ``z`` (2, n) normals.
    :meth:`HeightProposal.draw` and the chain kernel's births and relocations draw
    with it.

    Parameters
    ----------
    centres, sd : numpy.ndarray
        (n,) the data part's centres (``nan``: unknown) and spreads.
    u, z : numpy.ndarray
        (3, n) uniforms and (2, n) standard normals.
    data_weight : float
        The data part's weight.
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
        if u[0, k] < data_weight and math.isfinite(centres[k]):
            out[k] = centres[k] + sd[k] * z[0, k]
        else:
            out[k] = prior_height(u[1, k], u[2, k], z[1, k], prior_params)
            missing += math.isnan(out[k])
    return missing


@njit(cache=True, nogil=True)
def height_log_density(h, centres, sd, data_weight, prior_params, out):
    """``out[k]``: log of ``w N(h[k]; centres[k], sd[k]) + (1 - w) prior(h[k])``, the
    prior alone where the centre is ``nan`` (:meth:`HeightProposal.log_density`; the
    chain kernel's deaths price their heights with it).  Jitted: every birth, death and
    relocation asks for one or two heights, where Python's scalar maths cost ~30 us a
    call.

    Parameters
    ----------
    h : numpy.ndarray
        (k,) heights.
    centres, sd : numpy.ndarray
        (k,) the data part's centres (``nan``: unknown) and spreads.
    data_weight : float
        The data part's weight ``w``.
    prior_params : numpy.ndarray
        The height prior's :meth:`~bayestrack.models.priors.HeightPrior.params`.
    out : numpy.ndarray
        (k,) receives the log densities.
    """
    log_w = math.log(data_weight) if data_weight > 0 else -np.inf
    log_1w = math.log1p(-data_weight)
    for k in range(h.shape[0]):
        prior = height_log_pdf(h[k], prior_params)[0]
        if not math.isfinite(centres[k]):
            out[k] = prior
            continue
        z = (h[k] - centres[k]) / sd[k]
        a = log_w - 0.5 * z * z - 0.5 * math.log(2.0 * math.pi) - math.log(sd[k])
        b = log_1w + prior
        hi = max(a, b)
        out[k] = hi if hi == -np.inf else hi + math.log(math.exp(a - hi) + math.exp(b - hi))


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
