"""The engine protocol, what every inference engine returns, and the pieces they share.

- :class:`Engine`: built from ``(SceneModel, config, rng)``; ``run(frames, people)``
  yields one :class:`FrameEstimate` per frame;
- :class:`FrameEstimate`: one frame's people (positions, identities, covariances,
  per-person scores), the cost terms of the solution and, for samplers and filters,
  a :class:`Posterior` (samples, count probabilities, diagnostics);
- :class:`SequenceResult`: the estimates of a run, in frame order, with the table forms
  the method registry writes (``track_rows``, ``detect_rows``, ``tracks``);
- :func:`link` and :class:`Linker`: frame-to-frame identities by Hungarian assignment
  with a gate.

Engines consume a :class:`~bayestrack.models.SceneModel`; identities are non-negative
integers stable over a run.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np
import pandas as pd

__all__ = ["Engine", "FrameEstimate", "Posterior", "SequenceResult", "link", "Linker",
           "report_statures"]


@dataclass
class Posterior:
    """The sampled part of a frame's estimate.

    ``samples``: posterior draws of the configuration, each an (n, 2) array (n may vary
    from draw to draw for a sampler over the count); ``count_probs``: P(n = k) of the
    people in view, or ``None``; ``diagnostics``: the engine's statistics by name
    (``rhat``, ``ess``, ``acceptance``: numbers or dicts of numbers); ``result``: the
    engine's own result object for the frame (e.g. an RJMCMC ``FrameResult``, whose
    ``to_inference_data`` exports it to ArviZ).

    Parameters
    ----------
    samples : list of numpy.ndarray, optional
        Posterior draws, each (n, 2).
    count_probs : numpy.ndarray, optional
        P(n = k) for k = 0, 1, ...
    diagnostics : dict, optional
        The engine's statistics by name.
    result : object, optional
        The engine's own result object.
    """

    samples: list = field(default_factory=list)
    count_probs: np.ndarray | None = None
    diagnostics: dict = field(default_factory=dict)
    result: object = None

    @property
    def mode(self) -> int | None:
        """The most probable count, or ``None`` without a count posterior."""
        if self.count_probs is None:
            return None
        return int(np.argmax(self.count_probs))

    def to_inference_data(self):
        """The draws as ArviZ ``InferenceData``: the engine's own export where its
        result has one (RJMCMC: every chain's traces), else draws of one count as one
        chain of ``x`` and ``y`` per person (dimension ``person``), and ``h`` where the
        draws carry heights."""
        if hasattr(self.result, "to_inference_data"):
            return self.result.to_inference_data()
        import arviz as az

        draws = [np.asarray(d, float) for d in self.samples]
        shapes = {d.reshape(len(d), -1).shape if d.ndim else (0, 2) for d in draws}
        if len(shapes) != 1:
            raise ValueError("no draws of one count to export")
        S = np.stack([d.reshape(shapes.copy().pop()) for d in draws])
        names = ("x", "y", "h")[:S.shape[-1]]
        return az.from_dict(posterior={k: S[None, :, :, i] for i, k in enumerate(names)},
                            dims={k: ["person"] for k in names})


@dataclass
class FrameEstimate:
    """One frame's estimate.

    ``positions`` (n, 2) ground xy in metres, ``ids`` (n,) identities, ``covariances``
    (n, 2, 2) approximate posterior covariance of each position (the person's block of
    the inverse Gauss-Newton Hessian), ``scores`` (n,) posterior probability that each
    person is there given the others (``1 / (1 + exp(-d))`` with ``d`` the
    log-posterior drop when the person is removed).  ``cost`` is the objective
    minimised (negative log-posterior relative to the empty scene) and ``terms`` its
    parts: ``likelihood`` (negative log-likelihood relative to the empty scene),
    ``box``, ``distance``, ``temporal`` (energies in log-probability units),
    ``log_posterior`` (with the count prior and normalisers, comparable across counts).
    ``heights`` (n,) each person's estimated height (top of the head, metres) and
    ``height_sd`` (n,) its posterior sd, where the engine estimates them (``None``
    otherwise).  ``model_heights`` (n,), where set, are the state's heights: the
    heights of the model's shape the engine fitted, which :func:`report_statures`
    replaced by the measured statures in ``heights`` (:attr:`state` keeps them, so
    a warm start goes on from the fit).  ``girths`` (n,), where set, are the factors
    of the model's body radius the engine drew each person with (map and batch fit
    one for everyone, :meth:`~bayestrack.inference.map_engine.MapEngine.fit_girth`).

    Parameters
    ----------
    frame : int
        The frame.
    positions : numpy.ndarray, shape (n, 2)
        Ground positions, metres.
    ids : numpy.ndarray, shape (n,)
        Identities.
    covariances : numpy.ndarray, shape (n, 2, 2)
        Position covariances.
    scores : numpy.ndarray, shape (n,)
        Posterior probability of each person.
    cost : float, optional
        The objective minimised.
    terms : dict, optional
        Its parts, by name.
    iterations : int, optional
        The engine's iterations on the frame.
    converged : bool, optional
        Whether the engine converged.
    heights, height_sd : numpy.ndarray, shape (n,), optional
        Estimated heights and their posterior sd, metres.
    posterior : Posterior, optional
        The sampled part, for sampling engines.
    model_heights : numpy.ndarray, shape (n,), optional
        The fitted shape heights, where ``heights`` are measured statures.
    girths : numpy.ndarray, shape (n,), optional
        The body-radius factors each person was drawn with.
    seen : numpy.ndarray of bool, shape (n,), optional
        Which people are inside the area and seen by the cameras, where set: whom a
        count table counts (the rule of the count posterior,
        :meth:`RJMCMC.in_view <bayestrack.inference.rjmcmc.RJMCMC.in_view>`).
    """

    frame: int
    positions: np.ndarray
    ids: np.ndarray
    covariances: np.ndarray
    scores: np.ndarray
    cost: float = 0.0
    terms: dict = field(default_factory=dict)
    iterations: int = 0
    converged: bool = True
    heights: np.ndarray | None = None
    height_sd: np.ndarray | None = None
    posterior: Posterior | None = None
    model_heights: np.ndarray | None = None
    girths: np.ndarray | None = None
    seen: np.ndarray | None = None

    def __post_init__(self):
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 2)
        n = len(self.positions)
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(n)
        self.covariances = np.asarray(self.covariances, dtype=np.float64).reshape(n, 2, 2)
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(n)
        if self.heights is not None:
            self.heights = np.asarray(self.heights, dtype=np.float64).reshape(n)
        if self.height_sd is not None:
            self.height_sd = np.asarray(self.height_sd, dtype=np.float64).reshape(n)
        if self.model_heights is not None:
            self.model_heights = np.asarray(self.model_heights, dtype=np.float64).reshape(n)
        if self.girths is not None:
            self.girths = np.asarray(self.girths, dtype=np.float64).reshape(n)
        if self.seen is not None:
            self.seen = np.asarray(self.seen, dtype=bool).reshape(n)

    @property
    def n(self) -> int:
        return len(self.positions)

    def select(self, keep: np.ndarray) -> "FrameEstimate":
        """The estimate of the people ``keep`` picks (a boolean mask or indices): every
        per-person field subset alike, the rest kept.

        Parameters
        ----------
        keep : numpy.ndarray
            Boolean mask (n,) or indices of the people kept.

        Returns
        -------
        FrameEstimate
            The estimate of those people.
        """
        pick = (lambda a: None if a is None else np.asarray(a)[keep])
        return replace(self, positions=self.positions[keep], ids=self.ids[keep],
                       covariances=self.covariances[keep], scores=self.scores[keep],
                       heights=pick(self.heights), height_sd=pick(self.height_sd),
                       model_heights=pick(self.model_heights), girths=pick(self.girths),
                       seen=pick(self.seen))

    @property
    def state(self) -> np.ndarray:
        """(n, 3) rows ``x, y, h`` with heights (the fitted ``model_heights`` where
        set), else the (n, 2) positions."""
        h = self.model_heights if self.model_heights is not None else self.heights
        if h is None:
            return self.positions.copy()
        return np.column_stack([self.positions, h])

    def _height_fields(self, k: int) -> dict:
        out = {}
        if self.heights is not None:
            out["height"] = float(self.heights[k])
        if self.height_sd is not None:
            out["sh"] = float(self.height_sd[k])
        return out

    @classmethod
    def empty(cls, frame: int, **kwargs) -> "FrameEstimate":
        return cls(frame, np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2, 2)), np.zeros(0),
                   **kwargs)

    def track_rows(self) -> list[dict]:
        """Rows ``{id, x, y, sxx, sxy, syy, score}`` for the method registry (``score``
        left out where it is NaN: an engine without per-person scores), and ``height``,
        ``sh`` where estimated."""
        rows = []
        for k, (i, p, c, s) in enumerate(zip(self.ids, self.positions, self.covariances,
                                             self.scores)):
            row = {"id": int(i), "x": float(p[0]), "y": float(p[1]), "sxx": float(c[0, 0]),
                   "sxy": float(c[0, 1]), "syy": float(c[1, 1])}
            if not np.isnan(s):
                row["score"] = float(s)
            rows.append({**row, **self._height_fields(k)})
        return rows

    def detect_rows(self) -> list[dict]:
        """Rows ``{x, y, score}`` for the method registry (``score`` as in
        :meth:`track_rows`), and ``height``, ``sh`` where estimated."""
        return [{"x": float(p[0]), "y": float(p[1]),
                 **({} if np.isnan(s) else {"score": float(s)}), **self._height_fields(k)}
                for k, (p, s) in enumerate(zip(self.positions, self.scores))]


def report_statures(estimate: FrameEstimate, model, frame) -> FrameEstimate:
    """``estimate`` with each person's height the stature the data measure
    (:meth:`SceneModel.statures <bayestrack.models.SceneModel.statures>`: the top of the
    foreground over the person) and its sd, the engine's fitted heights kept in
    ``model_heights``: the one place every engine with heights in its state (map,
    batch, rjmcmc, ensemble) turns them into the heights it reports.  Unchanged
    without heights or when the model's ``observation.stature_sd`` is ``None``.

    The shape's fitted height is biased low on real bodies (the cylinder is wider
    than a torso, so a lower one shows more of the floor around a person) and
    carries no stature information that the crown of the silhouette does not.

    Parameters
    ----------
    estimate : FrameEstimate
        An engine's estimate (changed in place).
    model : bayestrack.models.SceneModel
        The model it was made with.
    frame : int or bayestrack.models.Observation
        The frame it is of.

    Returns
    -------
    FrameEstimate
        ``estimate``.
    """
    if estimate.heights is None or estimate.model_heights is not None or \
            model.observation_model.stature_sd is None:
        return estimate
    h, sd = model.statures(frame, estimate.positions)
    estimate.model_heights = estimate.heights
    estimate.heights, estimate.height_sd = h, sd
    return estimate


@dataclass
class SequenceResult:
    """The estimates of a run over frames, in frame order; ``cost`` and ``terms`` are
    those of the whole sequence (for batch MAP, including the temporal term).

    Parameters
    ----------
    estimates : list of FrameEstimate
        One per frame, in frame order.
    cost : float, optional
        The sequence's objective.
    terms : dict, optional
        Its parts, by name.
    """

    estimates: list[FrameEstimate]
    cost: float = 0.0
    terms: dict = field(default_factory=dict)

    @property
    def frames(self) -> list[int]:
        return [e.frame for e in self.estimates]

    def __len__(self) -> int:
        return len(self.estimates)

    def __iter__(self):
        return iter(self.estimates)

    def tracks(self) -> pd.DataFrame:
        """Table ``frame, id, x, y, sxx, sxy, syy, score`` (the tracks CSV)."""
        rows = [{"frame": e.frame, **r} for e in self.estimates for r in e.track_rows()]
        cols = ["frame", "id", "x", "y", "sxx", "sxy", "syy", "score"]
        cols += [c for c in ("height", "sh") if any(c in r for r in rows)]
        return pd.DataFrame(rows, columns=cols)


# -- the engine protocol ----------------------------------------------------------
@runtime_checkable
class Engine(Protocol):
    """What every inference engine offers (map, batch, rjmcmc, ensemble, pf).

    An engine is built as ``Engine(model, config, rng)``: a
    :class:`~bayestrack.models.SceneModel` (the run's one posterior, from a
    :class:`~bayestrack.models.ModelSpec`), the engine's configuration dataclass and a
    ``numpy.random.Generator`` (or seed) it owns.  ``run(frames, people=None)`` yields
    one :class:`FrameEstimate` per frame of ``frames`` (indices of the model's
    recording), in order, as each is done; ``people`` fixes the count.  An engine may
    also have ``detect(frames, people=None)``: per-frame estimates without memory.
    """

    def run(self, frames: Iterable[int], people: int | None = None
            ) -> Iterator[FrameEstimate]:
        ...


# -- identities ----------------------------------------------------------------
def link(prev: np.ndarray, cur: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(rows of prev, rows of cur)`` minimising the total ground distance among
    pairs closer than ``gate`` metres (Hungarian assignment, gated pairs excluded).

    Parameters
    ----------
    prev, cur : array_like, shape (n, 2)
        Positions of two frames, metres.
    gate : float
        Largest distance of a pair, metres.

    Returns
    -------
    rows, cols : numpy.ndarray of intp
        Indices into ``prev`` and ``cur`` of the pairs.
    """
    from scipy.spatial.distance import cdist

    from bayestrack.tracking.association import gnn_assign

    prev = np.asarray(prev, dtype=float).reshape(-1, 2)
    cur = np.asarray(cur, dtype=float).reshape(-1, 2)
    if not len(prev) or not len(cur):
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    d = cdist(prev, cur)
    return gnn_assign(d, d <= gate)


class Linker:
    """Gives the people of consecutive frames identities: each frame's positions are
    matched to the last known position of every track seen within ``max_gap`` frames
    (Hungarian on distance, gated at ``gate`` metres); the unmatched get new ids.

    Parameters
    ----------
    gate : float, optional
        Largest distance of a match, metres.
    max_gap : int, optional
        Frames a track may go unseen and still be matched.
    """

    def __init__(self, gate: float = 0.75, max_gap: int = 1):
        self.gate = gate
        self.max_gap = max_gap
        self._last: dict[int, tuple[int, np.ndarray]] = {}  # id -> (step, xy)
        self._step = 0
        self._next = 0

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        live = [(i, xy) for i, (s, xy) in self._last.items() if self._step - s <= self.max_gap]
        ids = np.full(len(positions), -1, dtype=np.int64)
        if live:
            rows, cols = link(np.array([xy for _, xy in live]), positions, self.gate)
            for r, c in zip(rows, cols):
                ids[c] = live[r][0]
        for c in np.flatnonzero(ids < 0):
            ids[c] = self._next
            self._next += 1
        self._step += 1
        for i, xy in zip(ids, positions):
            self._last[int(i)] = (self._step, xy.copy())
        return ids
