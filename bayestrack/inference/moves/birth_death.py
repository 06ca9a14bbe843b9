"""Birth and death of one person: the trans-dimensional pair that changes the count."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayestrack.inference.moves.base import (Move, MoveContext, Proposal, birth_given,
                                             pick_person)

__all__ = ["BirthDeath"]


@dataclass
class BirthDeath(Move):
    """Birth (probability ``birth_probability``) of a person drawn from the birth
    proposal ``q`` (the occupancy map: data-driven, mixed with a uniform density over
    the area), or death of a uniformly chosen person.

    Ratio.  Let ``f_n`` be the target density over ordered n-tuples (what
    ``SceneModel.log_posterior`` returns), ``p_b`` and ``p_d = 1 - p_b`` the sub-move
    probabilities.  Birth from x (n people) inserts u ~ q at one of the n + 1
    positions of the tuple, each with probability 1/(n + 1); the reverse death picks
    that person among n + 1, also with probability 1/(n + 1).  No Jacobian (u is
    appended to the state as is), so

        A_birth = f_{n+1}(x, u) p_d / (n+1)  /  (f_n(x) p_b q(u) / (n+1))
                = f_{n+1}(x, u) p_d / (f_n(x) p_b q(u)),

    and ``A_death`` is its inverse.  The 1/(n + 1) factors cancel *because* the
    target is over ordered tuples.  Written with the unordered (set) density
    ``g_n = n! f_n`` instead, the same move has the familiar Geyer-Moller factor:
    ``A = g_{n+1} p_d / ((n + 1) g_n p_b q(u))``; using that factor with ``f`` (or
    omitting it with ``g``) biases the count posterior by ``1/n!`` (or ``n!``) -- the
    negative control of the exact-enumeration test.

    With heights (``ctx.heights``), the new person's height h is drawn from the
    height proposal at u, and ``q(u)`` above becomes ``q(u) q_h(h | u)``.

    A birth proposal whose density depends on the state (see
    :func:`~bayestrack.inference.moves.base.birth_given`) is ``q(u | x)`` in both:
    the death of u from (x, u) evaluates it given x, the people who stay.

    Parameters
    ----------
    birth_probability : float, optional
        Probability of a birth rather than a death.
    """

    birth_probability: float = 0.5
    kinds = ("birth", "death")

    def __post_init__(self):
        if not 0 < self.birth_probability < 1:
            raise ValueError("BirthDeath.birth_probability must be in (0, 1)")

    def birth_log_ratio(self, n: int, log_q: float) -> float:
        """log proposal ratio of a birth from n to n + 1 people at a point of
        proposal log-density ``log_q`` (a death from n + 1 uses its negative)."""
        p = self.birth_probability
        if getattr(self, "_odds_of", None) != p:  # two numpy calls per move otherwise
            self._log_odds, self._odds_of = np.log1p(-p) - np.log(p), p
        return float(self._log_odds - log_q)

    def get_proposal(self, ctx: MoveContext) -> Proposal:
        if ctx.rng.random() < self.birth_probability:
            return self.birth_proposal(ctx)
        return self.death_proposal(ctx)

    def birth_proposal(self, ctx: MoveContext) -> Proposal:
        """The birth sub-move's proposal (:meth:`get_proposal` once it chose a birth;
        :func:`~bayestrack.inference.rjmcmc_kernels.birth_draw` draws the same in the
        chain kernel).

        Parameters
        ----------
        ctx : MoveContext
            The chain's view.

        Returns
        -------
        Proposal
            The birth.
        """
        r, rng = ctx.renderer, ctx.rng
        slot = r.free_slot()
        if slot < 0:
            return Proposal.impossible("birth")
        q = birth_given(ctx)
        u = q.sample(rng, 1)
        log_q = float(q.log_density(u)[0])
        h = None
        if ctx.heights is not None:
            h, log_qh = ctx.heights.draw(rng, u)
            log_q += float(log_qh[0])
        n = int(np.count_nonzero(r.active))
        return Proposal("birth", np.array([slot]), u, np.array([True]),
                        self.birth_log_ratio(n, log_q), new_h=h)

    def death_proposal(self, ctx: MoveContext) -> Proposal:
        """The death sub-move's proposal (:meth:`get_proposal` once it chose a death;
        :func:`~bayestrack.inference.rjmcmc_kernels.chain_steps` draws the same ratio
        in its kernel).

        Parameters
        ----------
        ctx : MoveContext
            The chain's view.

        Returns
        -------
        Proposal
            The death.
        """
        r = ctx.renderer
        k = pick_person(r, ctx.rng)
        if k is None:
            return Proposal.impossible("death")
        xy = r.positions[k:k + 1].copy()
        # the reverse birth's density: given everyone else
        log_q = float(birth_given(ctx, k).log_density(xy)[0])
        if ctx.heights is not None:
            log_q += float(ctx.heights.log_density(r.height_of(k), xy)[0])
        # A person the birth proposal could not have placed cannot die either.
        n = int(np.count_nonzero(r.active))
        ratio = -self.birth_log_ratio(n - 1, log_q) if log_q > -np.inf else -np.inf
        return Proposal("death", np.array([k]), xy, np.array([False]), ratio)
