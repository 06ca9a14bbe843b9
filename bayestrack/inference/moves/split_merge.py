"""Split of one person into a nearby pair, and merge of a nearby pair into one."""
from __future__ import annotations

from dataclasses import dataclass, field
from math import comb
from typing import Protocol

import numpy as np

from bayestrack.inference.moves.base import Move, MoveContext, Proposal, active_slots
from bayestrack.models.priors import _pairs

__all__ = ["SplitKernel", "DiscSplit", "SplitMerge"]


class SplitKernel(Protocol):
    """The dimension-matching transform ``(x, u) -> (x + u, x - u)`` and the law of u.

    ``draw(rng)`` returns ``(u, log q(u))``; ``log_q(u)`` the log density (or mass)
    of a given u, symmetric in its sign; ``log_jacobian`` the log of
    ``|d(x1, x2) / d(x, u)|``; ``mergeable(d)`` (m, 2) -> bool (m,) whether a pair
    with difference ``d = x1 - x2`` can come from a split (``d / 2`` in the support
    of q)."""

    log_jacobian: float

    def draw(self, rng: np.random.Generator) -> tuple[np.ndarray, float]: ...

    def log_q(self, u: np.ndarray) -> float: ...

    def mergeable(self, d: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class DiscSplit:
    """u uniform on the open disc of ``radius`` metres: the pair is less than
    ``2 radius`` apart.  Jacobian of ``x1 = x + u, x2 = x - u`` in the plane:
    ``|det [[I, I], [I, -I]]| = |(-2)^2| = 4``.

    Parameters
    ----------
    radius : float, optional
        The disc's radius, metres.
    log_jacobian : float, optional
        Log Jacobian of the transform (log 4).
    """

    radius: float = 0.5
    log_jacobian: float = float(np.log(4.0))

    def draw(self, rng):
        rho = self.radius * np.sqrt(rng.random())
        theta = 2 * np.pi * rng.random()
        return np.array([rho * np.cos(theta), rho * np.sin(theta)]), self.log_q(None)

    def log_q(self, u):
        return float(-np.log(np.pi * self.radius ** 2))

    def mergeable(self, d):
        d = np.asarray(d, dtype=float).reshape(-1, 2)
        return np.hypot(d[:, 0], d[:, 1]) < 2 * self.radius


def _mergeable_pairs(xy: np.ndarray, kernel: SplitKernel) -> tuple[np.ndarray, np.ndarray]:
    i, j = _pairs(len(xy))
    ok = kernel.mergeable(xy[i] - xy[j])
    return i[ok], j[ok]


@dataclass
class SplitMerge(Move):
    """Split (probability ``split_probability``) a uniformly chosen person at x into
    ``x + u`` and ``x - u`` (u ~ q, see :class:`SplitKernel`), or merge a pair chosen
    uniformly among the ``N(y)`` mergeable pairs of the configuration y into their
    midpoint.

    Ratio, on ordered tuples (see :mod:`~bayestrack.inference.moves.base`).  Split
    from x (n people): choose index i (1/n), draw u, put the two new people at a
    uniformly chosen ordered pair of positions of the (n + 1)-tuple
    (1/((n + 1) n)).  The reverse merge chooses that ordered pair (its unordered
    pair with 1/N(y), then an order, 1/2) and puts the midpoint at position i (1/n).
    With ``p_s``, ``p_m = 1 - p_s`` and the Jacobian J of the transform,

        A_split = f_{n+1}(y) p_m / (2 N(y)) / n  /  (f_n(x) p_s q(u) / n / ((n+1) n)) * J
                = f_{n+1}(y) / f_n(x) * p_m / p_s * C(n + 1, 2) / N(y) * J / q(u),

    and ``A_merge`` is its inverse (with n + 1 the current count and u half the
    pair's difference).  ``C(n + 1, 2) / N(y)`` is 1 when every pair is mergeable;
    the nearby-pair rule is what leaves it.

    With heights, the pair's heights are ``h + v`` and ``h - v`` with
    ``v ~ N(0, height_sd)``, and a merge gives both the mean: ``q(u)`` becomes
    ``q(u) N(v)`` and the Jacobian gains the factor 2 of ``(h, v) -> (h + v, h - v)``.

    Parameters
    ----------
    kernel : SplitKernel, optional
        The transform and the law of u (default :class:`DiscSplit`).
    split_probability : float, optional
        Probability of a split rather than a merge.
    height_sd : float, optional
        Spread of the pair's heights, metres.
    """

    kernel: SplitKernel = field(default_factory=DiscSplit)
    split_probability: float = 0.5
    height_sd: float = 0.1
    kinds = ("split", "merge")

    def _height_log_q(self, v: float) -> float:
        """log N(v; 0, height_sd) plus the log of the heights' Jacobian, 2."""
        s = self.height_sd
        return float(-0.5 * (v / s) ** 2 - np.log(s * np.sqrt(2 * np.pi)) - np.log(2.0))

    def __post_init__(self):
        if not 0 < self.split_probability < 1:
            raise ValueError("SplitMerge.split_probability must be in (0, 1)")

    def split_log_ratio(self, n: int, n_pairs: int, log_q: float) -> float:
        """log ratio of a split from n to n + 1 people leaving ``n_pairs`` mergeable
        pairs (a merge from n + 1 uses its negative)."""
        return float(np.log1p(-self.split_probability) - np.log(self.split_probability)
                     + np.log(comb(n + 1, 2)) - np.log(n_pairs) + self.kernel.log_jacobian
                     - log_q)

    def get_proposal(self, ctx: MoveContext) -> Proposal:
        r, rng = ctx.renderer, ctx.rng
        slots = active_slots(r)
        n = len(slots)
        if rng.random() < self.split_probability:
            free = r.free_slot()
            if n == 0 or free < 0:
                return Proposal.impossible("split")
            k = slots[rng.integers(n)]
            u, log_q = self.kernel.draw(rng)
            x = r.positions[k]
            new = np.array([x + u, x - u])
            after = np.concatenate((r.positions[slots[slots != k]], new))
            n_pairs = len(_mergeable_pairs(after, self.kernel)[0])
            new_h = None
            if ctx.heights is not None:
                v = self.height_sd * rng.standard_normal()
                h = r.height_of(k)
                new_h = np.array([h + v, h - v])
                log_q += self._height_log_q(v)
            return Proposal("split", np.array([k, free]), new, np.array([True, True]),
                            self.split_log_ratio(n, n_pairs, log_q), new_h=new_h)
        if n < 2:
            return Proposal.impossible("merge")
        xy = r.positions[slots]
        i, j = _mergeable_pairs(xy, self.kernel)
        if len(i) == 0:
            return Proposal.impossible("merge")
        q = rng.integers(len(i))
        a, b = slots[i[q]], slots[j[q]]
        mid = 0.5 * (r.positions[a] + r.positions[b])
        u = 0.5 * (r.positions[a] - r.positions[b])
        log_q = self.kernel.log_q(u)
        new_h = None
        if ctx.heights is not None:
            ha, hb = r.height_of(a), r.height_of(b)
            new_h = np.array([0.5 * (ha + hb), 0.5 * (ha + hb)])
            log_q += self._height_log_q(0.5 * (ha - hb))
        return Proposal("merge", np.array([a, b]), np.array([mid, mid]),
                        np.array([True, False]),
                        -self.split_log_ratio(n - 1, len(i), log_q), new_h=new_h)
