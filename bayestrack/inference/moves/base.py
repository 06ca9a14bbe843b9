"""The move protocol of the reversible-jump sampler.

As in emcee's ``moves/``, a move subclass supplies only :meth:`Move.get_proposal`:
which slots of the renderer change, to what, and the log of the proposal ratio
(``log q(x | x') - log q(x' | x)`` plus the log-Jacobian of a dimension-matching
transform, plus the log-ratio of the probabilities of choosing the reverse and the
forward sub-move).  The base class owns the acceptance test.

A move never sees the engine.  It gets a :class:`MoveContext`: the incremental
renderer of its chain (delta log-likelihood of the touched region only), the log
prior (a function of an (n, 2) array), the birth proposal (``sample(rng, n)`` and
``log_density(xy)``, the interface of :class:`~bayestrack.models.OccupancyMap`; one
whose density depends on the state also has ``given(people)``, see
:func:`birth_given`) and
the chain's generator, and in a chain whose state holds heights (issue 19) the
proposal of a new person's height (``heights``; ``None``: positions only, people of
the renderer's shape, and the log prior takes (n, 2) arrays).  With heights the log
prior takes (n, 3) states ``x, y, h`` and moves that create a person draw its height
from ``heights``, with its density in their ratios.

Labelling.  ``SceneModel.log_prior`` is a density over *ordered* tuples of positions
and is symmetric under permutations; the sampler's slots are an arbitrary order.
Every ratio below is derived for a chain on ordered tuples whose moves insert new
people at uniformly random positions of the tuple and remove uniformly chosen ones;
because the target and the moves are permutation-invariant, the slot order the
renderer keeps is immaterial (the chain on sets is the projection of that one).  See
the docstrings of the individual moves for the factors this leaves.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit

from bayestrack.render.kernels import shape_height
from bayestrack.render.pack import SceneRenderer

__all__ = ["BirthProposal", "MoveContext", "ChainState", "Proposal", "Move", "birth_given"]


class BirthProposal(Protocol):
    """Where new people are proposed: :class:`~bayestrack.models.OccupancyMap` or a
    lattice stand-in for exact tests.  ``log_density`` is per m^2 (or a log mass
    function on a lattice), ``-inf`` where the proposal cannot put anyone."""

    def sample(self, rng: np.random.Generator, n: int = 1) -> np.ndarray: ...

    def log_density(self, xy: np.ndarray) -> np.ndarray: ...


@dataclass
class MoveContext:
    """The narrow view of the model one chain's moves get.

    Parameters
    ----------
    renderer : bayestrack.render.SceneRenderer
        The chain's renderer (its slots are the state).
    log_prior : callable
        ``log_prior(X) -> float``.
    birth : BirthProposal
        Where new people are proposed.
    rng : numpy.random.Generator
        The chain's generator.
    heights : object, optional
        The height proposal (a :class:`~bayestrack.inference.moves.HeightProposal`) in a
        chain with heights, else ``None``.
    """

    renderer: SceneRenderer
    log_prior: Callable[[np.ndarray], float]
    birth: BirthProposal
    rng: np.random.Generator
    heights: object | None = None


@dataclass
class ChainState:
    """What a chain knows besides its renderer's slots: the log prior of the current
    configuration (its log-likelihood is ``-(renderer.cost + renderer.empty_cost)``).

    Parameters
    ----------
    log_prior : float
        Log prior of the current configuration.
    """

    log_prior: float

    @staticmethod
    def log_likelihood(renderer: SceneRenderer) -> float:
        return -(renderer.cost + renderer.empty_cost)


@dataclass
class Proposal:
    """A change of some slots: ``new_xy`` (k, 2), ``new_active`` (k,) and, in a chain
    with heights, ``new_h`` (k,) (``None``: the slots keep their heights) for
    ``slots`` (k,); ``log_ratio`` as in the module docstring (``-inf``: the move is
    impossible from this state and counts as a rejection).

    Parameters
    ----------
    kind : str
        The move kind (``"birth"``, ``"walk"``, ...).
    slots : numpy.ndarray of int64, shape (k,), optional
        The slots changed.
    new_xy : numpy.ndarray, shape (k, 2), optional
        Their new positions.
    new_active : numpy.ndarray of bool, shape (k,), optional
        Their new activity.
    log_ratio : float, optional
        Log of the proposal ratio times the Jacobian.
    new_h : numpy.ndarray, shape (k,), optional
        Their new heights.
    """

    kind: str
    slots: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    new_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    new_active: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    log_ratio: float = -np.inf
    new_h: np.ndarray | None = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(slots, new_xy, new_active, new_h)`` as the kernels take them: int64,
        float64 (k, 2), bool (k,) (one value broadcast to every slot) and float64 (k,),
        empty when the slots keep their heights; contiguous."""
        slots = np.ascontiguousarray(self.slots, dtype=np.int64).reshape(-1)
        new_active = np.asarray(self.new_active, dtype=np.bool_).reshape(-1)
        if len(new_active) != len(slots):
            new_active = np.broadcast_to(new_active, slots.shape)
        new_h = _NO_HEIGHTS if self.new_h is None else \
            np.ascontiguousarray(self.new_h, dtype=np.float64).reshape(-1)
        return (slots, np.ascontiguousarray(self.new_xy, dtype=np.float64).reshape(-1, 2),
                np.ascontiguousarray(new_active), new_h)

    @classmethod
    def impossible(cls, kind: str) -> "Proposal":
        return cls(kind)


def birth_given(ctx: MoveContext, leaving_out: int | None = None) -> BirthProposal:
    """The birth proposal given the people of the chain's state (all of them, or all
    but the slot ``leaving_out``): a proposal whose density depends on the state
    (one with a ``given(people)`` method, such as the unexplained foreground's) is
    conditioned on the people a move keeps, so that a birth and its reverse death, or
    a relocation both ways, evaluate the same density; any other is returned as is.

    Parameters
    ----------
    ctx : MoveContext
        The chain's view.
    leaving_out : int, optional
        A slot to leave out of the people given.

    Returns
    -------
    BirthProposal
        The proposal to draw or evaluate.
    """
    given = getattr(ctx.birth, "given", None)
    if given is None:
        return ctx.birth
    r = ctx.renderer
    keep = r.active.copy()
    if leaving_out is not None:
        keep[leaving_out] = False
    return given(r.positions[keep])


_NO_HEIGHTS = np.zeros(0)


@njit(cache=True, nogil=True)
def changed_state(positions, shapes, active, slots, new_xy, new_h, new_active, out):
    """Into ``out`` (capacity, 2), or (capacity, 3) with heights, the rows of the
    configuration after the change of ``slots`` (see :class:`Proposal`; ``new_h``
    empty: they keep their heights), in slot order; returns their number, or -1 if a
    new position or height is not finite.  One call instead of the dozen numpy calls
    of building that state (a slot's height is its shape's, as
    ``SceneRenderer.heights`` computes it)."""
    for j in range(new_xy.shape[0]):
        if not (math.isfinite(new_xy[j, 0]) and math.isfinite(new_xy[j, 1])):
            return -1
    for j in range(new_h.shape[0]):
        if not math.isfinite(new_h[j]):
            return -1
    heights = out.shape[1] == 3
    n = 0
    for i in range(positions.shape[0]):
        c = -1
        for j in range(slots.shape[0]):
            if slots[j] == i:
                c = j
        if not (new_active[c] if c >= 0 else active[i]):
            continue
        if c >= 0:
            out[n, 0] = new_xy[c, 0]
            out[n, 1] = new_xy[c, 1]
        else:
            out[n, 0] = positions[i, 0]
            out[n, 1] = positions[i, 1]
        if heights:
            if c >= 0 and new_h.shape[0] > 0:
                out[n, 2] = new_h[c]
            else:
                out[n, 2] = shape_height(shapes[i, 1], shapes[i, 2])
        n += 1
    return n


def active_slots(renderer: SceneRenderer) -> np.ndarray:
    """Indices of the occupied slots."""
    return renderer.active.nonzero()[0]  # np.flatnonzero is two Python calls more


def pick_person(renderer: SceneRenderer, rng: np.random.Generator) -> int | None:
    """One occupied slot chosen uniformly, the 1/n that death, walk and relocate put in
    their proposal ratios; ``None`` when nobody is there."""
    slots = active_slots(renderer)
    if len(slots) == 0:
        return None
    return int(slots[rng.integers(len(slots))])


class Move(ABC):
    """One proposal family.  ``kinds`` names the sub-moves it reports acceptance for
    (a paired move such as birth/death reports both)."""

    kinds: tuple[str, ...] = ()

    @abstractmethod
    def get_proposal(self, ctx: MoveContext) -> Proposal:
        """Draw a proposal from the renderer's current configuration."""

    def propose(self, ctx: MoveContext, state: ChainState) -> tuple[str, bool]:
        """Draw, price and accept or reject one proposal (Metropolis-Hastings-Green):
        accept with probability ``min(1, exp(d log prior + d log lik + log_ratio))``.
        Returns the sub-move's kind and whether it was accepted.

        :class:`~bayestrack.inference.rjmcmc.RJMCMC` runs the same test after
        :meth:`get_proposal` in its chain kernel
        (:func:`~bayestrack.inference.rjmcmc_kernels.chain_steps`) for a move that
        does not override this method; the two decide alike to the bit
        (``tests/test_rjmcmc_fastpaths.py``), so a change here is made there too."""
        p = self.get_proposal(ctx)
        if not p.log_ratio > -np.inf:
            return p.kind, False
        r = ctx.renderer
        slots, new_xy, new_active, new_h = p.arrays()
        after = np.empty((r.capacity, 2 if ctx.heights is None else 3))
        n = changed_state(r.positions, r.shapes, r.active, slots, new_xy, new_h, new_active,
                          after)
        # A non-finite position (a degenerate split, an overflowing step) is rejected
        # here rather than rendered: it would poison the z-buffer and the cost.
        if n < 0:
            return p.kind, False
        lp = ctx.log_prior(after[:n])
        if not lp > -np.inf:
            return p.kind, False
        log_u = np.log(ctx.rng.random())
        # The largest rise in cost this draw accepts: the renderer stops pricing as
        # soon as the rise is certain to be larger (exact early rejection).
        limit = lp - state.log_prior + p.log_ratio - log_u
        d_loglik = -r.propose(slots, new_xy, new_active, limit=limit,
                              new_heights=p.new_h)
        if log_u < lp - state.log_prior + d_loglik + p.log_ratio:
            r.accept()
            state.log_prior = lp
            return p.kind, True
        return p.kind, False
