"""Relocation of one person to a point drawn from the birth proposal."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bayestrack.inference.moves.base import (Move, MoveContext, Proposal, birth_given,
                                             pick_person)

__all__ = ["Relocate"]


@dataclass
class Relocate(Move):
    """Independence jump: a uniformly chosen person moves to v ~ q (the data-driven
    birth proposal), letting a misplaced person reach another blob of foreground in
    one step instead of a death and a birth.  The person is chosen with probability
    1/n both ways, so the proposal ratio is ``q(old) / q(v)``; no Jacobian.  With
    heights the person's new height comes from the height proposal at v, and each
    ``q`` includes the height's density at its point.  A state-dependent birth
    proposal is taken given the other people, the same both ways."""

    kinds = ("relocate",)

    def get_proposal(self, ctx: MoveContext) -> Proposal:
        r = ctx.renderer
        k = pick_person(r, ctx.rng)
        if k is None:
            return Proposal.impossible("relocate")
        q = birth_given(ctx, k)  # given the others, who stay put both ways
        new = q.sample(ctx.rng, 1)
        pts = np.concatenate((r.positions[k:k + 1], new))
        log_q = q.log_density(pts)
        h = None
        if ctx.heights is not None:
            h, log_qh = ctx.heights.draw(ctx.rng, new)
            log_q = log_q + np.array([ctx.heights.log_density(r.height_of(k), pts[:1])[0],
                                      log_qh[0]])
        return Proposal("relocate", np.array([k]), new, np.array([True]),
                        float(log_q[0] - log_q[1]), new_h=h)
