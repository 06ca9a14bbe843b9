"""The ``map`` method: per-frame MAP estimation of people's ground positions (first
paper, eq. 7) by Gauss-Newton steps taken one person at a time (each priced with the
incremental renderer and accepted on its own; optionally Powell's dogleg on the joint
normal equations), coarse to fine over a Gaussian image pyramid, warm-started from the
previous frame.

- Initialisation comes from the data: the peaks of the frame's ground occupancy
  (:meth:`SceneModel.occupancy`), never from ground truth.
- With a known count ``people = N`` the N strongest peaks are refined; missing people
  are added where foreground is left unexplained, and a person is moved there if that
  improves the posterior (which rescues a person lost by the warm start).
- With the count unknown, people are added where the unexplained foreground's
  occupancy peaks and removed when their removal raises the posterior
  (:meth:`SceneModel.log_posterior`, which includes the count prior and the per-person
  normaliser of the box prior), until neither helps.
- A frame without foreground gives no people, whatever the count.

``track`` links the frames' estimates into tracks (Hungarian on ground distance with a
gate, new ids for the unmatched).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numba import njit

from bayestrack.geometry import Rig
from bayestrack.inference.base import (FrameEstimate, Linker, SequenceResult,
                                       report_statures)
from bayestrack.inference.dogleg import DoglegConfig, dogleg, solve_normal
from bayestrack.methods import Method, register
from bayestrack.models.jacobian import (pixel_normal_equations, prior_normal_equations,
                                        slot_normal_equations)
from bayestrack.models.observation import Observation
from bayestrack.models.occupancy import evidence_bound, occupancy_map
from bayestrack.models.priors import person_prior_energy
from bayestrack.models.tempering import (SEEN_EXPONENT, SHAPE_BIAS_PIXELS, VIEW_PIXELS,
                                         at_reference_weights, camera_view_pixels,
                                         loss_pixels, renderer_view_information,
                                         shape_bias_covariance, view_covariance)
from bayestrack.render.pack import SceneRenderer

__all__ = ["MapConfig", "MapEngine", "MapAdapter", "ScenePyramid", "FrameProblem",
           "DescentResult", "MAP_MODEL", "METHOD"]


@dataclass(frozen=True)
class MapConfig:
    """Settings of the per-frame MAP engine.

    ``levels`` pyramid levels below full resolution are used from a cold start
    (``None``: as many as keep the coarsest image at least ``coarsest_width`` pixels
    wide); a warm start uses ``warm_levels`` (one level: its blur widens the basin
    of a person the prediction put off by a body width, at a quarter of the cost).
    ``solver`` is ``"person"`` (:meth:`FrameProblem.descend`: Gauss-Newton steps one
    person at a time, each accepted on its own; at most ``max_rounds`` rounds per
    level, a person stopping once its move is below ``xtol`` metres at full
    resolution, ``level_xtol`` times more per level) or ``"dogleg"`` (joint steps,
    :func:`~bayestrack.inference.dogleg.dogleg`).  ``dogleg`` is the trust-region
    setting (its ``initial_radius`` and ``max_radius`` also bound the person solver's
    steps), ``warm_radius`` the initial radius from a warm start (people move little
    between frames).  ``polish`` joint dogleg iterations at full resolution (trust
    radius ``polish_radius``) may follow the person solver: slower, more accurate
    where a person is seen by one camera only (see ``benchmarks/bench_map.py``).
    Covariances reuse the solver's last Hessian over everyone when it was built
    within ``hessian_reuse`` metres of the result.  Peaks for the initialisation are at least
    ``min_separation`` metres apart; a candidate for a new person is a peak of the
    unexplained foreground's occupancy stronger than ``birth_evidence`` times the
    frame's strongest occupancy peak and at least ``min_separation`` from everyone
    (0.1: a child of 1 m, seen by fewer pixels than an adult, gives about 0.2 of the
    strongest peak and was left out at 0.3; what a person's cylinder leaves of an
    articulated body, arms and shoulders, stays below 0.05; the posterior decides
    on every candidate).
    A frame whose strongest occupancy is below ``min_evidence`` (in units of
    occupancy per squared focal length, about square metres of visible surface; a
    person gives about 0.05) has nobody in it, whatever the count.
    ``count_rounds`` bounds the add/remove/move rounds per frame; ``link_gate``
    (metres) is the tracking gate.  ``edge_scale`` scales the silhouette terms of
    the Gauss-Newton curvature during optimisation (see
    :func:`~bayestrack.render.gradient.normal_equations`; covariances always use the
    plain ``J^T J``).  ``extrapolate`` lets each person go on along an accepted
    Gauss-Newton step while that keeps lowering the cost (dogleg solver; see
    :meth:`FrameProblem.extrapolate`).  With ``heights`` (the default) each person's
    height is a third parameter, started from the data
    (:meth:`SceneModel.data_heights`: the top of the foreground over the person) and
    refined with the positions; without, everyone has the shape's height.  The
    height reported is the measured stature
    (:func:`~bayestrack.inference.base.report_statures`), the fitted one the
    estimate's ``model_heights``.
    ``girths``: the body-radius factors of the model's shape tried at every cold
    start (:meth:`MapEngine.fit_girth`); the engine keeps the one of the highest
    posterior for the frames that follow (None: the model's own radius).  The
    cylinder is wider than an articulated torso: on realistic simulations the best
    factor is 0.6-0.8 for adults and children alike, and the model's radius cost map
    MOTP 0.038 against 0.023 m with a 0.15 m one (seeds 0-3, 4 people, 20 frames),
    while on ``--ideal`` data (the model's own cylinders) the fit picks 1.
    Reported covariances account for the person model's shape bias: each camera's
    view of a person is worth ``view_pixels`` independent pixels, less the less of
    the person it shows (``seen_exponent``;
    :func:`~bayestrack.models.tempering.view_covariance`, :meth:`MapEngine.covariances`);
    ``view_pixels=None`` widens the Laplace covariance by one factor per person
    instead, each person's image worth ``effective_pixels`` pixels
    (:func:`~bayestrack.models.tempering.shape_bias_covariance`, whose 50 % ellipses
    over-cover), and ``effective_pixels=None`` reports the plain Laplace covariance,
    10^5 times too narrow on realistic data.
    With ``warm_start`` (the default) :meth:`MapEngine.track` starts each frame from
    the previous frame's people; without, every frame starts cold, on its own, so
    that the frames of a long recording can be split among Dask workers
    (``--workers``) and still give the serial table.

    Parameters
    ----------
    levels : int, optional
        Pyramid levels of a cold start.
    coarsest_width, warm_levels : int, optional
        As above.
    dogleg : bayestrack.inference.dogleg.DoglegConfig, optional
        The trust region.
    warm_radius : float, optional
        Initial radius of a warm start, metres.
    min_separation, birth_evidence, min_evidence : float, optional
        Initialisation and new people.
    count_rounds, max_rounds : int, optional
        Rounds per frame and per level.
    link_gate : float, optional
        The tracking gate, metres.
    edge_scale : float, optional
        Scale of the silhouette curvature.
    extrapolate, heights : bool, optional
        As above.
    solver : {"person", "dogleg"}, optional
        The solver.
    xtol, level_xtol, hessian_reuse : float, optional
        Tolerances, metres (``level_xtol`` a factor per level).  ``xtol`` is 1 mm on
        warm frames too: a looser step test in metres lost accuracy on the realistic
        simulator (``benchmarks/bench_map_accuracy.py``, 8 people at 376x240, 20
        frames a seed), though it saved rounds (5 -> 3 a warm frame at 3 mm):
        3 mm on warm frames lowered the 50 % ellipse coverage from 0.561 to 0.509
        on held-out seeds 10-24 (14 of 15 seeds lower; xtol 1.1 mm, a change that
        should not matter, moved it by -0.024 +- 0.011), 2 mm raised MOTP by 0.08 cm
        and lowered the 90 % coverage from 0.849 to 0.826 on seeds 25-34, while the
        errors in metres barely moved (likely: stopping short matters along a person's
        well-determined direction, across which its reported ellipse is narrow).  A
        test on the cost decrease (a person stopping once a step gains less than
        1e-7 of the cost) did not lessen the work on ``bench_map.py``'s scene (12.2
        normal-equation passes a warm frame either way).
    polish : int, optional
        Joint dogleg iterations after the person solver.
    polish_radius : float, optional
        Their trust radius, metres.
    girths : tuple of float or None, optional
        Body-radius factors tried at a cold start.
    effective_pixels : float or None, optional
        Independent pixels a person's image is worth for the reported covariance
        (and batch's data weights); None: the plain Laplace covariance.
    view_pixels : float or None, optional
        Independent pixels one camera's view of a person is worth for the reported
        covariance at a focal length of ``VIEW_FOCAL`` pixels (at focal length ``f``
        times ``(VIEW_FOCAL / f)^FOCAL_POWER``,
        :func:`~bayestrack.models.tempering.camera_view_pixels`); None: one factor
        per person from ``effective_pixels`` instead.
    seen_exponent : float, optional
        The power of the share of a person a view shows in its weight.
    warm_start : bool, optional
        Start each frame from the previous frame's people.
    """

    levels: int | None = None
    coarsest_width: int = 90
    warm_levels: int = 1
    dogleg: DoglegConfig = field(default_factory=DoglegConfig)
    warm_radius: float = 0.1
    min_separation: float = 0.4
    birth_evidence: float = 0.1
    count_rounds: int = 8
    min_evidence: float = 0.005
    link_gate: float = 0.75
    edge_scale: float = 1.0
    extrapolate: bool = True
    solver: str = "person"
    max_rounds: int = 20
    xtol: float = 1e-3
    level_xtol: float = 4.0
    hessian_reuse: float = 0.01
    polish: int = 0
    polish_radius: float = 0.02
    heights: bool = True
    girths: tuple[float, ...] | None = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    effective_pixels: float | None = SHAPE_BIAS_PIXELS
    view_pixels: float | None = VIEW_PIXELS
    seen_exponent: float = SEEN_EXPONENT
    warm_start: bool = True

    def __post_init__(self):
        if self.solver not in ("person", "dogleg"):
            raise ValueError("MapConfig.solver must be 'person' or 'dogleg'")
        if self.effective_pixels is not None and not self.effective_pixels > 0:
            raise ValueError("MapConfig.effective_pixels must be positive or None")
        if self.view_pixels is not None and not self.view_pixels > 0:
            raise ValueError("MapConfig.view_pixels must be positive or None")
        if not self.seen_exponent >= 0:
            raise ValueError("MapConfig.seen_exponent must be non-negative")
        if self.girths is not None and (not len(self.girths) or
                                        not all(g > 0 for g in self.girths)):
            raise ValueError("MapConfig.girths must be positive factors or None")

    def n_levels(self, width: int) -> int:
        if self.levels is not None:
            return int(self.levels)
        n = 0
        while width // 2 ** (n + 1) >= self.coarsest_width:
            n += 1
        return n


# -- the pyramid -----------------------------------------------------------------
def _pyr_down(img: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Masked Gaussian reduction: the average of ``img`` over the valid pixels under
    the pyrDown kernel, and the valid fraction; invalid pixels never bleed in."""
    den = cv2.pyrDown(mask)
    num = cv2.pyrDown(img * mask)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(den > 1e-6, num / den, 0.0)
    return out, den


class ScenePyramid:
    """A :class:`SceneModel` per level of a ``cv2.pyrDown`` pyramid of the rig's images
    (level 0 is the model itself), and the reduction of an observation to a level.

    Per level the cameras are :meth:`Camera.pyramid_level`, the empty scene is the
    masked reduction of the full-resolution one, and observations are reduced with
    masked averaging; weights are multiplied by 4 per level so that a coarse pixel
    counts as the four it stands for, keeping the data-to-prior balance.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The full-resolution model (level 0).
    """

    def __init__(self, model):
        self.model = model
        self._models = {0: model}

    def level_model(self, level: int):
        if level not in self._models:
            from bayestrack.models import SceneModel

            fine = self.level_model(level - 1)
            rig = Rig(tuple(c.pyramid_level(1) for c in fine.rig.cameras), fine.area,
                      fine.rig.fps)
            self._models[level] = SceneModel(rig, fine.shape, fine.observation_model,
                                             fine.prior, self._reduced_empties(fine),
                                             motion=fine.motion, level=fine.level + 1)
            if fine.moving and fine.posed_frame is not None:  # built mid-frame: pose it too
                coarse = self._models[level]
                coarse.pose(fine.posed_frame, empty=coarse.empty)
        return self._models[level]

    @staticmethod
    def _reduced_empties(fine) -> list[np.ndarray]:
        empties = []
        for img in fine.pack.split(fine.empty):
            e, den = _pyr_down(np.ascontiguousarray(img, dtype=np.float64),
                               np.ones(img.shape))
            empties.append(e)
        return empties

    def pose(self, frame: int) -> None:
        """On a moving rig, pose every level at ``frame`` (the model's own empty
        scene, reduced level by level as at construction)."""
        if not self.model.moving:
            return
        self.model.pose(frame)
        for level in sorted(self._models)[1:]:
            fine, coarse = self._models[level - 1], self._models[level]
            coarse.pose(frame, empty=coarse.pack.flatten(self._reduced_empties(fine)))

    def reduce(self, obs: Observation, level: int) -> Observation:
        """``obs`` (full resolution) reduced to ``level``."""
        for lev in range(1, level + 1):
            fine = self.level_model(lev - 1)
            coarse = self.level_model(lev)
            fp, cp = fine.pack, coarse.pack
            P = cp.n_pixels
            o_l, w_l, raw_l = np.empty(P), np.empty(P), np.empty(P)
            fg_l = np.empty(P, dtype=bool)
            for c, cam in enumerate(fp.cameras):
                a, b = fp.offsets[c], fp.offsets[c + 1]
                ca, cb = cp.offsets[c], cp.offsets[c + 1]
                w = obs.weight[a:b].reshape(cam.shape)
                valid = w > 0
                o = obs.obs[a:b].reshape(cam.shape)
                raw = obs.raw[a:b].reshape(cam.shape)
                fg = obs.foreground[a:b].reshape(cam.shape).astype(np.float64)
                if valid.all():  # nothing to mask: plain reductions, valid fraction 1
                    den = None
                    nums = [cv2.pyrDown(np.ascontiguousarray(x)) for x in (o, raw, fg)]
                else:
                    vf = valid.astype(np.float64)
                    den = cv2.pyrDown(vf)
                    with np.errstate(invalid="ignore", divide="ignore"):
                        nums = [np.where(den > 1e-6, cv2.pyrDown(x * vf) / den, 0.0)
                                for x in (o, raw, fg)]
                wl = 4.0 * cv2.pyrDown(np.ascontiguousarray(w))
                if den is not None:
                    wl[den < 0.25] = 0.0
                keep = wl > 0
                w_l[ca:cb] = wl.ravel()
                o_l[ca:cb] = nums[0].ravel()
                raw_l[ca:cb] = np.where(keep, nums[1], 0.0).ravel()
                fg_l[ca:cb] = ((nums[2] > 0.5) & keep).ravel()
            empty = coarse.empty
            obs = Observation(obs=np.where(fg_l, o_l, empty), empty=empty, weight=w_l,
                              foreground=fg_l, raw=raw_l, cameras_present=obs.cameras_present)
        return obs


# -- one frame's least-squares problem ---------------------------------------------
def show(renderer: SceneRenderer, X: np.ndarray) -> float:
    """Make ``X`` (n, 2), or (n, 3) with heights, the renderer's committed
    configuration (slots 0..n-1) and return its cost; renders only when it is not that
    already (optimisers leave the renderer at their result, and every later question
    is asked there)."""
    n = len(X)
    if not (renderer.active[:n].all() and not renderer.active[n:].any()
            and np.array_equal(renderer.positions[:n], X[:, :2])
            and (X.shape[1] == 2
                 or np.array_equal(renderer.shapes[:n], renderer.shapes_for(X[:, 2])))):
        return renderer.set_people(X)
    return renderer.cost


def _propose_one(renderer: SceneRenderer, k: int, y: np.ndarray, limit: float = np.inf
                 ) -> float:
    """``renderer.propose`` of person ``k`` moved to ``y`` (x, y, or x, y, h), the
    arguments made the arrays its fast path takes: the person solver prices about a
    hundred steps a frame, each of which spent more in numpy's conversions than in
    the kernel's own overhead."""
    y = np.asarray(y, dtype=np.float64)
    return renderer.propose(np.array([k], dtype=np.int64),
                            np.ascontiguousarray(y[:2]).reshape(1, 2), np.ones(1, dtype=np.bool_), limit,
                            np.ascontiguousarray(y[2:3]) if len(y) == 3 else None)


def _dims(X) -> int:
    """Parameters per person of a state: 3 with heights, else 2."""
    X = np.asarray(X)
    return 3 if X.ndim == 2 and X.shape[1] == 3 else 2


class FrameProblem:
    """``0.5 |r|^2`` of one frame at one level as the dogleg wants it: ``cost(x)`` and
    ``normal(x)``, x the flat positions; reuses the last rendering when ``normal`` is
    asked at the point ``cost`` was just evaluated.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The model at the problem's level.
    renderer : bayestrack.render.SceneRenderer
        A renderer set to the frame's observation.
    edge_scale : float, optional
        Scale of the silhouette curvature.
    heights : bool, optional
        Each person's height is a third parameter.
    """

    def __init__(self, model, renderer: SceneRenderer, edge_scale: float = 1.0,
                 heights: bool = False):
        self.model = model
        self.renderer = renderer
        self.edge_scale = edge_scale
        #: with heights, x holds ``x, y, h`` per person, else ``x, y``
        self.heights = heights
        self.d = 3 if heights else 2
        self._prior_params = model.prior_params()

    def _render(self, x: np.ndarray) -> float:
        return show(self.renderer, x.reshape(-1, self.d))

    def cost(self, x: np.ndarray) -> float:
        return self._render(x) + self.model.prior_energy(x.reshape(-1, self.d))

    def extrapolate(self, x: np.ndarray, p: np.ndarray, doublings: int = 4) -> np.ndarray:
        """From the accepted point ``x`` (reached by step ``p``), move each person on
        along its part of ``p``, doubling the stride while the cost keeps falling.

        Gauss-Newton on a z-buffer steps about a pixel at a time: the cost is piecewise
        linear in a silhouette's position while ``J^T J`` prices edges as quadratic.
        Pricing one person's longer stride with the incremental renderer costs a
        fraction of a render, far less than another Gauss-Newton iteration."""
        X = x.reshape(-1, self.d).copy()
        P = p.reshape(-1, self.d)
        self._render(x)
        r = self.renderer
        e0 = self.model.prior_energy(X)
        for k in range(len(X)):
            stride = P[k].copy()
            if math.hypot(*stride) < 1e-4:
                continue
            for _ in range(doublings):
                Y = X.copy()
                Y[k] += stride
                e1 = self.model.prior_energy(Y)
                delta = r.propose([k], Y[k:k + 1], limit=e0 - e1) + e1 - e0
                if not delta < 0:
                    break
                r.accept()
                X, e0 = Y, e1
                stride = 2 * stride
        x_new = X.ravel()
        return x_new

    def normal(self, x: np.ndarray):
        c = self._render(x)
        H, g = pixel_normal_equations(self.renderer, self.edge_scale, self.heights)
        Hp, gp, cp = prior_normal_equations(self.model, x.reshape(-1, self.d))
        return H + Hp, g + gp, c + cp

    # -- one person at a time -----------------------------------------------------
    def _person_prior(self, k: int, xy, near: np.ndarray, tether=None) -> float:
        """The prior energy of the terms involving person ``k`` if it stood at ``xy``
        (:func:`~bayestrack.models.priors.person_prior_energy`: its box term, the
        distance terms of the pairs with the positions ``near`` (m, 2), the others
        that can come within the distance prior's range, and with a height ``xy[2]``
        its ``-log p(h)``) and, with ``tether = (W, C)``, the quadratic
        ``W[k] |xy - C[k]|^2`` (log-probability units; the batch engine's temporal
        prior)."""
        e = person_prior_energy(np.asarray(xy, dtype=np.float64), near, *self._prior_params)
        if tether is not None and tether[0][k] > 0:
            dx, dy = float(xy[0]) - tether[1][k, 0], float(xy[1]) - tether[1][k, 1]
            e += tether[0][k] * (dx * dx + dy * dy)
        return e

    def _coupled(self, X: np.ndarray) -> np.ndarray:
        """(n, n) people whose steps interact: boxes (grown by the Jacobian's pixel
        reach) overlapping in some camera, or closer than the distance prior's range."""
        n = len(X)
        b = self.renderer.bboxes[:, :n]
        ok = b[..., 0] <= b[..., 1]
        lo_u, hi_u, lo_v, hi_v = (b[..., q] for q in range(4))

        def meet(lo, hi):  # intervals [lo, hi] grown by 2 pixels overlap
            return (lo[:, :, None] <= hi[:, None, :] + 2) & (lo[:, None, :] <= hi[:, :, None] + 2)

        ov = meet(lo_u, hi_u) & meet(lo_v, hi_v) & ok[:, :, None] & ok[:, None, :]
        diff = X[:, None, :2] - X[None, :, :2]
        return ov.any(axis=0) | (np.hypot(diff[..., 0], diff[..., 1]) < self.model.prior.delta)

    #: the Cauchy (steepest-descent) step is tried as well when the Gauss-Newton step
    #: turns further than this cosine from the gradient and did poorly
    CAUCHY_COSINE = 0.9
    #: doubling an accepted stride is tried when the cost fell by between these
    #: multiples of the quadratic model's prediction.  An edge's cost is piecewise
    #: linear, so where the step is long the model under-predicts it by about 2 (the
    #: ratio of a linear decrease to a quadratic one at the model's minimum) and
    #: doubling pays; below the lower bound curvature really stops the step; far
    #: above the upper one the step was sub-pixel and the gain a pixel flip, which a
    #: longer step seldom repeats.
    DOUBLE_RATIO = (0.75, 3.0)
    TRIALS = (1.0, 0.25, 4.0)

    def _line_search(self, k, start, e0, p, g, H, near, max_length, doublings, tether=None,
                     commit=False):
        """The best point ``start + t p`` for ``t`` in 1 (else 1/4), then 2, 4, ...
        while the cost keeps falling: ``(cost change, point, evaluations, whether it
        was the last proposal priced, agreement with the model at the first accepted
        t, whether the point is committed)``; the point is ``None`` when no step helps.

        With ``commit``, a step about to be doubled is committed first and each
        longer stride priced from the last one committed, so that the one that fails
        needs no pricing again to go back (on the reference scene's warm frames 13 of
        a frame's ~119 proposals were such re-pricings); the decisions are the same up
        to rounding (each stride compared with the best so far either way).  Used for
        the Gauss-Newton direction only: a stride that doubles agreed with its model
        (``rho`` >= 0.75), so no Cauchy step is tried after it from the same start."""
        r = self.renderer
        n_eval = 0
        for t in self.TRIALS:
            y = start + t * p
            n_eval += 1
            # only a decrease is taken: pricing stops once one is impossible
            prior = self._person_prior(k, y, near, tether) - e0
            d = _propose_one(r, k, y, -prior) + prior
            if d < 0:
                break
        else:
            return 0.0, None, n_eval, False, 0.0, False
        q = t * p
        predicted = -(g @ q + 0.5 * q @ H @ q)
        rho = -d / predicted if predicted > 0 else 0.0
        best, best_y, last = d, y, True
        if not self.DOUBLE_RATIO[0] <= rho <= self.DOUBLE_RATIO[1]:
            return best, best_y, n_eval, last, rho, False
        if commit:
            r.accept()
            e_best = self._person_prior(k, best_y, near, tether)
            for y in _doubled(start, p, t, doublings, max_length):
                n_eval += 1
                e_y = self._person_prior(k, y, near, tether)
                d = _propose_one(r, k, y, e_best - e_y) + e_y - e_best
                if not d < 0:
                    break
                r.accept()
                best, best_y, e_best = best + d, y, e_y
            return best, best_y, n_eval, True, rho, True
        for y in _doubled(start, p, t, doublings, max_length):
            n_eval += 1
            prior = self._person_prior(k, y, near, tether) - e0
            d = _propose_one(r, k, y, best - prior) + prior
            if not d < best:
                last = False
                break
            best, best_y, last = d, y, True
        return best, best_y, n_eval, last, rho, False

    def choose(self, X: np.ndarray, alternative: np.ndarray) -> np.ndarray:
        """``X`` (n, 2) with each person moved to its row of ``alternative`` where that
        lowers the cost (one person at a time, in order); the renderer is left at the
        result."""
        X = np.array(X, dtype=float).reshape(-1, self.d)
        r = self.renderer
        self._render(X.ravel())
        for k in range(len(X)):
            y = alternative[k]
            if np.array_equal(y, X[k]):
                continue
            near = np.delete(X[:, :2], k, axis=0)
            prior = self._person_prior(k, y, near) - self._person_prior(k, X[k], near)
            d = _propose_one(r, k, y, -prior) + prior
            if d < 0:
                r.accept()
                X[k] = y
        return X

    def descend(self, x0: np.ndarray, radius: float, config: DoglegConfig = DoglegConfig(),
                max_rounds: int = 20, doublings: int = 4, xtol: float | None = None,
                wake: float | None = None, tether=None, views: bool = False
                ) -> "DescentResult":
        """Minimise ``0.5 |r|^2`` from ``x0`` one person at a time (block coordinate
        descent with Gauss-Newton blocks).

        Each round takes, for every person still moving, the Newton step of its own
        2x2 block of ``J^T J`` (capped at ``radius``), priced exactly with the
        incremental renderer and accepted on its own if it lowers the cost, else tried
        at a quarter; an accepted stride is doubled while the cost keeps falling (the
        z-buffer's cost is piecewise linear in an edge's position, so Gauss-Newton
        steps about a pixel at a time).  A joint step is all-or-nothing: one person
        whose step fails shrinks everyone's trust region.  A person stops once its
        move is below ``xtol`` (default ``config.xtol``), and is woken when someone
        whose box overlaps its own, or who is within the distance prior's range,
        moves by more than ``wake`` (default ``4 xtol``).  The normal equations of a
        round cover only the moving people's boxes.  ``tether = (W (n,), C (n, 2))``
        adds ``W[k] |x_k - C[k]|^2`` to the objective (the batch engine's temporal
        prior, whose terms to the neighbouring frames sum to one such quadratic); the
        returned cost includes it.  With ``views`` the result also holds each camera's
        part of each person's block of ``J^T J`` (what
        :meth:`MapEngine.view_information` needs) from the last round that visited
        them, in the pass that round makes anyway: built within ``xtol`` of where the
        person ends (a longer move is visited again) and before neighbours' moves
        shorter than ``wake`` (a longer one wakes them), as the Laplace covariance
        reuses a Hessian built within ``MapConfig.hessian_reuse`` of the result.  The
        renderer is left at the result."""
        dim = self.d
        X = np.asarray(x0, dtype=np.float64).reshape(-1, dim).copy()
        n = len(X)
        r = self.renderer
        xtol = config.xtol if xtol is None else xtol
        wake = 4 * xtol if wake is None else wake
        reach = self.model.prior.delta + config.max_radius
        self._render(X.ravel())
        moving = np.ones(n, dtype=bool)
        visit = np.zeros(r.capacity, dtype=bool)
        rounds = evaluations = 0
        full = None
        by_camera = np.zeros((len(r.pack), r.capacity, dim, dim)) if views else None
        while moving.any() and rounds < max_rounds:
            rounds += 1
            visit[:] = False
            visit[:n] = moving
            JtJ, Jtr, *blocks = slot_normal_equations(r, visit, self.edge_scale, self.heights,
                                                      views)
            if views:
                by_camera[:, visit] = blocks[0][:, visit]
            Hp, gp, _ = prior_normal_equations(self.model, X)
            if tether is not None:  # residuals sqrt(2 W) (x - C), on positions only
                w2 = np.zeros((n, dim))
                w2[:, :2] = 2.0 * tether[0][:, None]
                dev = np.zeros((n, dim))
                dev[:, :2] = X[:, :2] - tether[1]
                Hp = Hp + np.diag(w2.ravel())
                gp = gp + (w2 * dev).ravel()
            if moving.all():  # every row exact: the whole Hessian, for the covariance
                full = (X.copy(), JtJ[:dim * n, :dim * n] + Hp)
            moved = np.zeros(n)
            blocks, grads, steps, solved = _person_steps(JtJ, Jtr, Hp, gp, moving, dim,
                                                         config.damping)
            for k in np.flatnonzero(moving):
                if not solved[k]:
                    continue
                H, g, p_gn = blocks[k], grads[k], steps[k]
                start = X[k].copy()
                dist = np.hypot(*(X[:, :2] - start[:2]).T)
                close = dist < reach
                close[k] = False
                near = X[close, :2]
                e0 = self._person_prior(k, start, near, tether)
                best, best_y, last, rho, committed = 0.0, None, False, 0.0, False
                directions = [p_gn]
                gHg = float(g @ H @ g)
                if gHg > 0:
                    cauchy = -(float(g @ g) / gHg) * g
                    if p_gn @ cauchy < self.CAUCHY_COSINE * math.hypot(*p_gn) * math.hypot(*cauchy):
                        directions.append(cauchy)
                for i, p in enumerate(directions):
                    if i == 1 and best_y is not None and rho >= 0.5:
                        break  # the Gauss-Newton step did as the model said: keep it
                    length = math.hypot(*p)
                    if length > radius:
                        p = p * (radius / length)
                        length = radius
                    if length < xtol:
                        continue
                    # the Gauss-Newton stride may commit its doublings: one that
                    # doubles has rho >= 0.75, so the Cauchy step is not tried after
                    d, y, n_eval, was_last, rho_i, committed = self._line_search(
                        k, start, e0, p, g, H, near, radius, doublings, tether, i == 0)
                    evaluations += n_eval
                    if i == 0:
                        rho = rho_i
                    if y is not None and d < best:
                        best, best_y, last = d, y, was_last
                    elif n_eval:
                        last = False
                if best_y is None:
                    continue
                if not committed:
                    if not last:
                        _propose_one(r, k, best_y)
                        evaluations += 1
                    r.accept()
                X[k] = best_y
                moved[k] = math.hypot(*(best_y - start))
            movers = moved >= wake
            moving = (moved >= xtol) | (self._coupled(X)[movers].any(axis=0) if movers.any()
                                        else False)
        cost = r.cost + self.model.prior_energy(X)
        if tether is not None:
            cost += float(np.sum(tether[0] * np.sum((X[:, :2] - tether[1]) ** 2, axis=1)))
        return DescentResult(X.ravel(), cost, rounds,
                             evaluations, not moving.any(), *(full or (None, None)),
                             None if by_camera is None else by_camera[:, :n])


def _doubled(start, p, t, doublings, max_length):
    """The points ``start + t p`` with ``t`` doubled up to ``doublings`` times, while the
    stride stays within ``max_length``: the longer steps a line search tries."""
    for _ in range(doublings):
        t *= 2
        if t * math.hypot(*p) > max_length:
            return
        yield start + t * p


@njit(cache=True)
def _floored(x, floor):
    """Python's ``max(x, floor)`` (``x`` kept unless ``floor`` is larger, NaN too)."""
    return floor if floor > x else x


@njit(cache=True)
def _step2(H, g, damping, p):
    """``p = -(H + lambda I)^-1 g`` for a 2x2 block ``H`` (``lambda`` as in
    :func:`~bayestrack.inference.dogleg.solve_normal`; a scaled gradient step where
    the damped block is not positive definite); False when ``g`` is zero.  The
    inverse written out, with the products and sums of the numpy expression it
    replaced."""
    if not (g[0] != 0.0 or g[1] != 0.0):
        return False
    lam = damping * _floored(0.5 * abs(H[0, 0] + H[1, 1]), 1e-12) + 1e-12
    a, b, c, d = H[0, 0] + lam, H[0, 1], H[1, 0], H[1, 1] + lam
    det = a * d - b * c
    if not det > 0:
        scale = abs(a) + abs(d)
        p[0] = -g[0] / scale
        p[1] = -g[1] / scale
    else:
        p[0] = -(d * g[0] - b * g[1]) / det
        p[1] = -(a * g[1] - c * g[0]) / det
    return True


@njit(cache=True)
def _step_block(H, g, damping, p):
    """:func:`_step2` for a block of any size (a person's x, y, h).  The damped system
    is solved by LAPACK's ``gesv``, as ``numpy.linalg.solve`` does (the same bits on
    200,000 random blocks tried); a singular or non-finite solution, or one that
    climbs, falls back to a scaled gradient step."""
    d = g.shape[0]
    nonzero = False
    trace = 0.0
    for i in range(d):
        nonzero |= g[i] != 0.0
        trace += H[i, i]
    if not nonzero:
        return False
    lam = damping * _floored(trace / d, 1e-12) + 1e-12
    A = H.copy()
    for i in range(d):
        A[i, i] += lam
    ok = True
    try:
        x = np.linalg.solve(A, g)
    except Exception:  # singular, or not finite
        ok = False
        x = g
    if ok:
        pg = 0.0
        for i in range(d):
            p[i] = -x[i]
            ok &= math.isfinite(p[i])
            pg += p[i] * g[i]
        ok &= not pg > 0
    if not ok:
        diag = 0.0
        for i in range(d):
            diag += abs(H[i, i])
        for i in range(d):
            p[i] = -g[i] / (diag + lam)
    return True


@njit(cache=True)
def _person_steps(JtJ, Jtr, Hp, gp, moving, dim, damping):
    """Each moving person's block of the Gauss-Newton system, ``JtJ`` (pixels, over
    the renderer's slots) plus ``Hp`` (prior), its gradient ``Jtr + gp``, and its
    Newton step (:func:`_step2`, :func:`_step_block`): ``blocks`` (n, d, d),
    ``grads`` (n, d), ``steps`` (n, d) and whether each was solved (n,), in one call
    per round rather than a dozen numpy calls per person."""
    n = moving.shape[0]
    blocks = np.zeros((n, dim, dim))
    grads = np.zeros((n, dim))
    steps = np.zeros((n, dim))
    solved = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        if not moving[k]:
            continue
        o = dim * k
        for a in range(dim):
            grads[k, a] = Jtr[o + a] + gp[o + a]
            for b in range(dim):
                blocks[k, a, b] = JtJ[o + a, o + b] + Hp[o + a, o + b]
        if dim == 2:
            solved[k] = _step2(blocks[k], grads[k], damping, steps[k])
        else:
            solved[k] = _step_block(blocks[k], grads[k], damping, steps[k])
    return blocks, grads, steps, solved


@dataclass
class DescentResult:
    """The outcome of :meth:`FrameProblem.descend`: positions (flat), cost, rounds of
    steps, cost evaluations (proposals priced), whether everyone stopped, and the
    Gauss-Newton Hessian ``H`` (dn, dn; ``J^T J`` with the optimiser's edge scale, plus
    the prior's; d = 3 with heights) at ``H_at`` (n, d), the start of the last round that visited everyone
    (``None`` if none did).

    Parameters
    ----------
    x : numpy.ndarray
        Flat parameters.
    cost : float
        Their cost.
    iterations, evaluations : int
        Rounds and cost evaluations.
    converged : bool
        Whether everyone stopped.
    H_at : numpy.ndarray, shape (n, d), optional
        Where ``H`` was built.
    H : numpy.ndarray, shape (dn, dn), optional
        The Gauss-Newton Hessian.
    views : numpy.ndarray, shape (C, n, d, d), optional
        Each camera's part of each person's diagonal block of ``J^T J`` (the
        optimiser's edge scale) from the last round that visited them, when asked
        for.
    """

    x: np.ndarray
    cost: float
    iterations: int
    evaluations: int
    converged: bool
    H_at: np.ndarray | None = None
    H: np.ndarray | None = None
    views: np.ndarray | None = None


class MapEngine:
    """Per-frame MAP of a :class:`SceneModel` (see the module docstring).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    config : MapConfig, optional
        The settings.
    """

    def __init__(self, model, config: MapConfig = MapConfig()):
        self.model = model
        self.config = config
        self.pyramid = ScenePyramid(model)
        self._renderers: dict[int, SceneRenderer] = {}
        self._observed: dict[int, Observation] = {}
        self._reference: float | None = None
        self._hessian = None  # (observation, positions, H) of the last full round
        #: (observation, state, per-camera blocks) of the last full-resolution search
        #: (:meth:`view_information`)
        self._views = None
        #: the fitted body-radius factor of the model's shape (:meth:`fit_girth`) and
        #: the shape every renderer of the engine draws
        self.girth = 1.0
        self.shape = model.shape
        # occupancy weights points by depth^2, so evidence scales with focal length^2
        f2 = np.mean([c.K[0, 0] * c.K[1, 1] for c in model.rig.cameras])
        self._min_evidence = config.min_evidence * f2

    # -- plumbing ---------------------------------------------------------------
    def _renderer(self, level: int, obs: Observation) -> SceneRenderer:
        m = self.pyramid.level_model(level)
        cap = m.prior.max_people + 1
        r = self._renderers.get(level)
        if r is None:
            r = self._renderers[level] = SceneRenderer(m.pack, self.shape, cap)
        if self._observed.get(level) is not obs:
            r.active[:] = False
            m.set_observation(r, obs)
            self._observed[level] = obs
        return r

    def set_girth(self, factor: float) -> None:
        """Draw everyone with the model's shape, its body radius times ``factor``.

        Parameters
        ----------
        factor : float
            The body-radius factor (1: the model's shape).
        """
        factor = float(factor)
        if factor == self.girth:
            return
        self.girth = factor
        base = self.model.shape
        self.shape = base if factor == 1.0 else \
            replace(base, body_radius=base.body_radius * factor)
        for r in self._renderers.values():
            r.set_base(self.shape)
        self._observed.clear()  # re-render with the new shape at the next question
        self._hessian = self._views = None

    def fit_girth(self, X: np.ndarray, obs: Observation) -> np.ndarray:
        """The girth of the highest posterior among ``MapConfig.girths``, from ``X``
        refined at full resolution with each; the engine keeps it (:attr:`girth`).

        One factor for everyone: the body's misfit is mostly the cylinder's
        (articulated adults and children both fit best at 0.6-0.9 of the model's
        radius), and one parameter fitted on everyone's pixels is stable from the
        first frame on, where a person seen at an edge could not fix their own.  The
        search climbs from the current girth to its neighbours in ``girths`` while
        the posterior rises (measured unimodal over the factors on every frame
        tried), so the model's own cylinders cost one refinement more than a plain
        cold start.

        Parameters
        ----------
        X : numpy.ndarray
            The people, (n, 2) or (n, 3) with heights, fitted with the current girth.
        obs : Observation
            The frame at full resolution.

        Returns
        -------
        numpy.ndarray
            ``X`` refined with the girth chosen.
        """
        cfg = self.config
        X = np.asarray(X, float)
        if not cfg.girths or not len(X):
            return X
        factors = sorted(set(float(g) for g in cfg.girths) | {self.girth})
        start = factors.index(self.girth)
        scores = {start: (self.log_posterior(X, obs), X)}

        def score(i):
            if i not in scores:
                self.set_girth(factors[i])
                Y = self.refine(X, obs, 0, cfg.warm_radius).x.reshape(X.shape)
                scores[i] = (self.log_posterior(Y, obs), Y)
            return scores[i][0]

        best = start
        for step in (-1, 1):
            i = best
            while 0 <= i + step < len(factors) and score(i + step) > score(best):
                i = best = i + step
            if best != start:
                break  # it climbed one way: the other way falls (unimodal)
        self.set_girth(factors[best])
        return scores[best][1]

    def refine(self, X: np.ndarray, obs: Observation, level: int = 0,
               radius: float | None = None):
        """Minimise the negative log-posterior from ``X`` on ``obs`` (already reduced to
        ``level``) with the configured solver; returns its
        :class:`DescentResult` or :class:`~bayestrack.inference.dogleg.DoglegResult`."""
        m = self.pyramid.level_model(level)
        cfg = self.config
        problem = FrameProblem(m, self._renderer(level, obs), cfg.edge_scale, _dims(X) == 3)
        x0 = np.asarray(X, float).ravel()
        if cfg.solver == "person":
            # the covariance's per-camera blocks come with the full-resolution search
            # when they are its own (plain J^T J, every pixel's noise at sigma)
            views = level == 0 and cfg.edge_scale == 1.0 and cfg.view_pixels is not None \
                and cfg.effective_pixels is not None \
                and at_reference_weights(m.observation_model, obs.weight)
            # on a coarse level nobody is woken by a neighbour's move, only their own
            # (full resolution refines everyone after): on bench_map.py's 58 warm
            # frames of seeds 0-1, 1,195 of level 1's 2,700 visits were such wakings,
            # and 20 of them moved the person woken
            res = problem.descend(x0, cfg.dogleg.initial_radius if radius is None else radius,
                                  cfg.dogleg, cfg.max_rounds,
                                  xtol=cfg.xtol * cfg.level_xtol ** level,
                                  wake=np.inf if level > 0 else None, views=views)
            if level == 0 and res.H is not None and cfg.edge_scale == 1.0:
                self._hessian = (obs, res.H_at, res.H)
            if views:
                self._views = (obs, res.x.reshape(-1, _dims(X)).copy(), res.views)
            return res
        return dogleg(x0, problem.cost, problem.normal, cfg.dogleg, radius,
                      problem.extrapolate if cfg.extrapolate else None)

    def _coarse_to_fine(self, X: np.ndarray, levels: list[Observation], radius: float):
        res = None
        d = _dims(X)
        start = np.array(X, dtype=float).reshape(-1, d)
        for level in range(len(levels) - 1, -1, -1):
            if level == 0 and len(levels) > 1 and self.config.solver == "person":
                # A coarse level's optimum can sit a few centimetres off the full
                # resolution one (its sharp model against a blurred image); where the
                # start was closer, each person keeps whichever is better here.
                problem = FrameProblem(self.model, self._renderer(0, levels[0]),
                                       heights=d == 3)
                X = problem.choose(X, start)
            res = self.refine(X, levels[level], level, radius)
            X = res.x.reshape(-1, d)
        cfg = self.config
        if cfg.polish and cfg.solver == "person" and len(X):
            # joint steps escape the narrow valleys (a person seen by one camera is
            # pinned across its line of sight, free along it) where one-person steps
            # stall on the pixel staircase
            problem = FrameProblem(self.model, self._renderer(0, levels[0]), cfg.edge_scale,
                                   d == 3)
            polish = dogleg(X.ravel(), problem.cost, problem.normal,
                            DoglegConfig(initial_radius=cfg.polish_radius,
                                         max_iterations=cfg.polish),
                            None, problem.extrapolate if cfg.extrapolate else None)
            X = polish.x.reshape(-1, d)
            if cfg.edge_scale == 1.0:
                self._hessian = (levels[0], X.copy(), polish.H)
        return X, res

    def log_posterior(self, X: np.ndarray, obs: Observation) -> float:
        r = self._renderer(0, obs)
        return self.model.log_prior(X) - (r.empty_cost + show(r, X))

    def _removal_gains(self, X: np.ndarray, obs: Observation) -> np.ndarray:
        """Log-posterior drop (n,) when each person alone is removed."""
        r = self._renderer(0, obs)
        show(r, X)
        lp_prior = self.model.log_prior(X)
        out = np.empty(len(X))
        for k in range(len(X)):
            d_lik = r.propose([k], X[k:k + 1], [False])
            out[k] = d_lik + (lp_prior - self.model.log_prior(np.delete(X, k, axis=0)))
        return out

    def _candidate(self, X: np.ndarray, obs: Observation, reference: float,
                   anywhere: bool = False):
        """The strongest peak of the foreground no one explains, or ``None``; with
        heights, the peak's state (its data height, see :meth:`_with_heights`).
        ``anywhere``, for a known count still short of its people: the peak may be as
        weak as any, and when everything is explained it may lie on explained
        foreground, or failing that anywhere in the area, so that ``fit(people=n)``
        returns n people."""
        r = self._renderer(0, obs)
        show(r, X)
        valid = obs.foreground & (obs.weight > 0)
        masks = [valid & (r.ids < 0)] + ([valid] if anywhere else [])
        floor = 1e-12 if anywhere else max(self.config.birth_evidence * reference,
                                           self._min_evidence)
        def place(p):
            return self._with_heights(p[None], obs)[0] if self.config.heights else p

        for mask in masks:
            if not mask.any():
                continue
            # below the floor there is no peak to find, and the map need not be made
            if evidence_bound(obs.raw, mask) < floor:
                continue
            occ = occupancy_map(self.model.pack, obs.raw, mask, self.model.area)
            for p in occ.peaks(self.config.min_separation, min_evidence=floor):
                p = self._beside(X, p, push=anywhere)
                if p is not None:
                    return place(p)
        if anywhere:  # no foreground left at a distance: the spot of the area farthest
            a = self.model.area  # from everyone (the count is given, not found)
            gx, gy = np.meshgrid(np.linspace(a.xmin, a.xmax, 25), np.linspace(a.ymin, a.ymax, 25))
            grid = np.column_stack([gx.ravel(), gy.ravel()])
            far = np.min(np.hypot(grid[:, None, 0] - X[None, :, 0],
                                  grid[:, None, 1] - X[None, :, 1]), axis=1) if len(X) else \
                -np.hypot(*(grid - grid.mean(axis=0)).T)
            return place(grid[int(np.argmax(far))])
        return None

    def _beside(self, X: np.ndarray, p: np.ndarray, push: bool) -> np.ndarray | None:
        """``p`` if it is at least ``min_separation`` from everyone; else, with
        ``push`` and more than half of that from the nearest person, ``p`` pushed
        straight away from them to ``min_separation``; else ``None``.  What a
        neighbour's body leaves of a person beside them is their far side, so the
        unexplained foreground's peak sits nearer the neighbour than they stand: on
        the reference scene a person 0.54 m from another left their peak 0.39 m from
        the other's estimate, it was refused at 0.4 m, and with the count given the
        tenth person went to the area's far corner (benchmarks/bench_map.py's cold
        start).  Only a given count pushes: with the count unknown, a second cylinder
        pushed beside a realistic body was accepted (crowds of 8, seeds 1-4: 5-22
        false positives)."""
        sep = self.config.min_separation
        if not len(X):
            return p
        d = np.hypot(*(X[:, :2] - p).T)
        k = int(np.argmin(d))
        if d[k] >= sep:
            return p
        if not push or d[k] <= 0.5 * sep:
            return None
        q = X[k, :2] + (p - X[k, :2]) * (sep / d[k])
        return q if np.min(np.hypot(*(X[:, :2] - q).T)) >= sep * (1 - 1e-9) else None

    def _with_heights(self, X: np.ndarray, obs: Observation) -> np.ndarray:
        """Positions (n, 2) with each person's height from the data (n, 3)."""
        X = np.asarray(X, float).reshape(-1, 2)
        return np.column_stack([X, self.model.data_heights(obs, X)])

    # -- the engine ---------------------------------------------------------------
    def fit(self, frame, people: int | None = None, init: np.ndarray | None = None
            ) -> FrameEstimate:
        """The MAP estimate of one frame (index or :class:`Observation`): ``people``
        fixes the count; ``init`` (n, 2), or (n, 3) with heights, warm-starts from
        earlier positions (positions alone get their heights from the data)."""
        if not isinstance(frame, Observation):
            self.pyramid.pose(frame)  # a moving rig's cameras of this frame
        obs = self.model.frame(frame)
        index = int(frame) if not isinstance(frame, Observation) else -1
        cfg = self.config
        d = 3 if cfg.heights else 2
        if not obs.foreground.any() or people == 0:
            return self.estimate(index, obs, np.zeros((0, d)), 0, True)
        warm = init is not None and len(init) > 0
        occ = None
        if not warm or self._reference is None:
            occ = self.model.occupancy(obs)
            self._reference = float(occ.evidence.max())
            if self._reference < self._min_evidence:  # speckle only: nobody there
                return self.estimate(index, obs, np.zeros((0, d)), 0, True)
        # the strongest occupancy of the last cold start sets the birth threshold
        reference = self._reference
        if warm:
            X = np.asarray(init, float)
            if _dims(X) != d:
                X = X[:, :2] if d == 2 else self._with_heights(X, obs)
            n_levels, radius = cfg.warm_levels, cfg.warm_radius
        else:
            # every cold start fits the girth afresh from the model's shape, so a
            # frame's estimate does not depend on the frames before it
            self.set_girth(1.0)
            n_levels, radius = cfg.n_levels(self.model.rig.cameras[0].width), None
            X = occ.peaks(cfg.min_separation)
            if people is not None:
                if len(X) < people:  # weaker local maxima too
                    more = occ.peaks(cfg.min_separation, min_evidence=1e-12)
                    extra = [p for p in more if not len(X) or
                             np.min(np.hypot(*(X - p).T)) >= cfg.min_separation]
                    X = np.vstack([X, np.array(extra).reshape(-1, 2)])
                X = X[:people]
            if cfg.heights:
                X = self._with_heights(X, obs)
        levels = [obs] + [self.pyramid.reduce(obs, lev) for lev in range(1, n_levels + 1)]
        iterations = 0
        if len(X):
            X, res = self._coarse_to_fine(X, levels, radius)
            iterations += res.iterations
            if not warm:
                X = self.fit_girth(X, obs)
        X, extra_it = self._adjust(X, obs, people, reference)
        return self.estimate(index, obs, X, iterations + extra_it, True)

    def _adjust(self, X: np.ndarray, obs: Observation, people: int | None,
                reference: float) -> tuple[np.ndarray, int]:
        """Births, deaths and moves at full resolution until none raises the posterior
        (known count: until there are ``people``, then moves only)."""
        cfg = self.config
        max_people = self.model.prior.max_people
        lp = self.log_posterior(X, obs)
        iterations = 0

        def refine(Y):
            nonlocal iterations
            res = self.refine(Y, obs, 0, cfg.warm_radius)
            iterations += res.iterations
            Y = res.x.reshape(-1, _dims(Y))
            return Y, self.log_posterior(Y, obs)

        for _ in range(cfg.count_rounds):
            changed = False
            if people is not None and len(X) > people:
                gains = self._removal_gains(X, obs)
                X, lp = refine(np.delete(X, np.argsort(gains)[:len(X) - people], axis=0))
                changed = True
            short = people is not None and len(X) < people
            cand = self._candidate(X, obs, reference, anywhere=short)
            if cand is not None and len(X) < (max_people if people is None else people):
                Y, lpy = refine(np.vstack([X, cand]))
                if people is not None or lpy > lp:
                    X, lp, changed = Y, lpy, True
                    cand = None
            if len(X) and (people is None or (cand is not None and len(X) == people)):
                gains = self._removal_gains(X, obs)
                worst = int(np.argmin(gains))
                if people is None:
                    Y, lpy = refine(np.delete(X, worst, axis=0))
                else:  # move the least useful person to the unexplained foreground
                    Y = X.copy()
                    Y[worst] = cand
                    Y, lpy = refine(Y)
                if lpy > lp:
                    X, lp, changed = Y, lpy, True
            if not changed:
                break
        return X, iterations

    def _final_hessian(self, X: np.ndarray, obs: Observation) -> np.ndarray:
        """The Gauss-Newton Hessian (``J^T J`` plus the prior's) at ``X``: the one the
        optimiser last built over everyone, if it is of this frame and within
        ``hessian_reuse`` metres of ``X`` (a Laplace approximation, the curvature of a
        pixel-quantised cost varies little within a pixel), else built anew."""
        m = self.model
        if self._hessian is not None:
            o, at, H = self._hessian
            if o is obs and at.shape == X.shape and \
                    np.max(np.hypot(*(at[:, :2] - X[:, :2]).T)) <= self.config.hessian_reuse:
                return H
        r = self._renderer(0, obs)
        show(r, X)
        H, _ = pixel_normal_equations(r, heights=_dims(X) == 3)
        return H + prior_normal_equations(m, X)[0]

    def person_pixels(self, obs: Observation, X: np.ndarray) -> np.ndarray:
        """The measured pixels (n,) each person of ``X`` covers in ``obs``: the ``N`` of
        the shape-bias model (:func:`~bayestrack.models.tempering.shape_bias_factor`).

        Parameters
        ----------
        obs : Observation
            The frame at full resolution.
        X : numpy.ndarray
            The people, (n, 2) or (n, 3) with heights.

        Returns
        -------
        numpy.ndarray
            (n,) pixel counts; the renderer is left at ``X``.
        """
        X = np.asarray(X, float)
        X = X if _dims(X) == 3 else X.reshape(-1, 2)
        r = self._renderer(0, obs)
        show(r, X)
        seen = (r.ids >= 0) & (obs.weight > 0)
        return np.bincount(r.ids[seen], minlength=len(X))[:len(X)]

    def inlier_observation(self, obs: Observation, X: np.ndarray) -> Observation:
        """``obs`` with each pixel's weight times its inlier probability with the people
        ``X`` drawn (:meth:`ObservationModel.inlier_weights
        <bayestrack.models.ObservationModel.inlier_weights>`): on the robust loss, the
        Gaussian likelihood whose mode is the robust one at ``X``.

        Parameters
        ----------
        obs : Observation
            The frame at full resolution.
        X : numpy.ndarray
            The people, (n, 2) or (n, 3) with heights (e.g. the MAP).

        Returns
        -------
        Observation
            A copy with those weights (``obs`` itself on the Gaussian loss); the
            renderer is left at ``X``.
        """
        om = self.model.observation_model
        if om.loss == "gaussian":
            return obs
        X = np.asarray(X, float)
        r = self._renderer(0, obs)
        show(r, X if _dims(X) == 3 else X.reshape(-1, 2))
        return replace(obs, weight=om.inlier_weights(r.obs - r.depth, obs.weight))

    def covariances(self, obs: Observation, X: np.ndarray) -> np.ndarray:
        """Each person's reported covariance (n, d, d) at ``X`` (d = 3 with heights):
        by default from its views (:func:`~bayestrack.models.tempering.view_covariance`
        with ``view_pixels`` and ``seen_exponent``); with ``view_pixels`` None the
        Laplace covariance widened by one factor per person
        (:func:`~bayestrack.models.tempering.shape_bias_covariance`); with
        ``effective_pixels`` None the plain Laplace covariance.

        Parameters
        ----------
        obs : Observation
            The frame at full resolution.
        X : numpy.ndarray
            The people, (n, 2) or (n, 3) with heights.

        Returns
        -------
        numpy.ndarray
            (n, d, d) covariances; the renderer is left at ``X``.
        """
        cfg, om = self.config, self.model.observation_model
        X = np.asarray(X, float)
        X = X if _dims(X) == 3 else X.reshape(-1, 2)
        d = _dims(X)
        if cfg.effective_pixels is None or cfg.view_pixels is None:
            cov = covariance_blocks(self._final_hessian(X, obs), cfg.dogleg.damping, d)
            # the Hessian may have rendered elsewhere
            return shape_bias_covariance(cov, self.person_pixels(obs, X),
                                         loss_pixels(cfg.effective_pixels, om.loss),
                                         om.tempering)
        views, prior, pixels, seen = self.view_information(obs, X)
        return view_covariance(views, prior, pixels, seen,
                               camera_view_pixels(cfg.view_pixels, om.loss,
                                                  self.model.rig.cameras),
                               om.tempering, cfg.seen_exponent, cfg.dogleg.damping)

    def view_information(self, obs: Observation, X: np.ndarray):
        """What :func:`~bayestrack.models.tempering.view_covariance` needs at ``X``
        (:func:`~bayestrack.models.tempering.renderer_view_information`, with the
        search's own camera blocks where it ended at ``X``).

        Parameters
        ----------
        obs : Observation
            The frame at full resolution.
        X : numpy.ndarray
            The people, (n, 2) or (n, 3) with heights.

        Returns
        -------
        views : numpy.ndarray
            (cameras, n, d, d) each person's block of each camera's ``J^T J``; at the
            state the last full-resolution search ended at, the search's own (each
            person's from its last visit, see :meth:`FrameProblem.descend`: within
            0.5 % of a fresh pass on ``bench_map.py``'s frames; the pass it saves was 7 %
            of a warm frame).
        prior : numpy.ndarray
            (n, d, d) each person's block of the prior's.
        pixels : numpy.ndarray
            (n, cameras) measured pixels each person's model covers per camera.
        seen : numpy.ndarray
            (n, cameras) the share of the person each view shows: the share of its
            pixels no other person hides (over all cameras) times the share of its
            outline in that camera off the image border
            (:func:`~bayestrack.models.tempering.border_outline_fractions`).
            The renderer is left at ``X``.
        """
        X = np.asarray(X, float)
        X = X if _dims(X) == 3 else X.reshape(-1, 2)
        r = self._renderer(0, obs)
        show(r, X)  # slots 0..n-1 are X's people
        searched = self._views is not None and self._views[0] is obs and \
            np.array_equal(self._views[1], X)
        return renderer_view_information(self.model, r, X,
                                         views=self._views[2] if searched else None)

    def estimate(self, index: int, obs: Observation, X: np.ndarray, iterations: int = 0,
                 converged: bool = True) -> FrameEstimate:
        """The :class:`FrameEstimate` of the configuration ``X`` (n, 2), or (n, 3) with
        heights, on ``obs``: its cost and cost terms, each person's Laplace covariance
        (from the Gauss-Newton Hessian at ``X``) and score (the posterior probability
        that the person is there given the others).  Identities are ``0..n-1``.

        Parameters
        ----------
        index : int
            The frame's number (-1 for an observation given directly).
        obs : Observation
            The frame at full resolution.
        X : numpy.ndarray
            The people, e.g. an optimiser's result.
        iterations, converged
            The optimiser's statistics, reported as they are.

        Returns
        -------
        FrameEstimate
        """
        m = self.model
        X = np.asarray(X, float)
        X = X if _dims(X) == 3 else X.reshape(-1, 2)
        r = self._renderer(0, obs)
        lik = show(r, X)
        terms = {"likelihood": float(lik),
                 "box": m.prior.alpha * _box(X[:, :2], m) / m.observation_model.energy_scale,
                 "distance": 0.0, "temporal": 0.0}
        terms["distance"] = float(m.prior_energy(X) - terms["box"])
        terms["log_posterior"] = float(m.log_prior(X) - (r.empty_cost + lik))
        if not len(X):
            return FrameEstimate.empty(index, cost=0.0, terms=terms, iterations=iterations,
                                       converged=converged)
        d = _dims(X)
        cov = self.covariances(obs, X)
        gains = self._removal_gains(X, obs)
        scores = 1.0 / (1.0 + np.exp(-np.clip(gains, -50, 50)))
        heights = X[:, 2] if d == 3 else None
        height_sd = np.sqrt(np.maximum(cov[:, 2, 2], 0.0)) if d == 3 else None
        est = FrameEstimate(index, X[:, :2], np.arange(len(X)), cov[:, :2, :2], scores,
                            cost=float(lik + m.prior_energy(X)), terms=terms,
                            iterations=iterations, converged=converged, heights=heights,
                            height_sd=height_sd, girths=np.full(len(X), self.girth))
        return report_statures(est, m, obs)

    def track(self, frames, people: int | None = None):
        """Per-frame MAP over ``frames``, each warm-started from the previous one, linked
        into tracks; yields one :class:`FrameEstimate` (with track ids) per frame."""
        linker = MapAdapter.linker(self.config)
        prev = None
        for f in frames:
            est = self.fit(f, people, init=prev)
            est.ids = linker(est.positions)
            prev = est.state if est.n and self.config.warm_start else None
            yield est

    def run(self, frames, people: int | None = None) -> SequenceResult:
        """:meth:`track` collected into a :class:`SequenceResult`."""
        ests = list(self.track(frames, people))
        return SequenceResult(ests, cost=float(sum(e.cost for e in ests)))


def _box(X, model) -> float:
    from bayestrack.models.priors import box_energy

    return box_energy(X, model.area)


def covariance_blocks(H: np.ndarray, damping: float = 1e-6, d: int = 2) -> np.ndarray:
    """Per-person d x d blocks (n, d, d) of ``H^-1`` (the Laplace approximation of the
    posterior covariance from the Gauss-Newton Hessian; d = 3 with heights)."""
    n = H.shape[0] // d
    inv = np.column_stack([solve_normal(H, e, damping) for e in np.eye(d * n)])
    inv = 0.5 * (inv + inv.T)
    return np.stack([inv[d * k:d * k + d, d * k:d * k + d] for k in range(n)])


# -- the registered method ------------------------------------------------------------
class MapAdapter:
    """The ``map`` method's :class:`~bayestrack.inference.base.Engine`: ``run`` is
    :meth:`MapEngine.track` (warm-started frames linked into tracks), ``detect`` a
    cold-start :meth:`MapEngine.fit` per frame.  ``rng`` is accepted for the protocol;
    the MAP is deterministic.  The method's model is the common one with the robust
    loss (:data:`MAP_MODEL` says why; the engine itself takes whatever model it is
    given).  On simulated scenes (4 people, 12 frames, 3 cameras at 188x120, seeds 0
    and 2, MOTA 1 throughout) the robust loss gives MOTP 0.050 and 0.036 m against the
    Gaussian's 0.099 and 0.055 m (realistic people), 0.010 and 0.007 m against 0.012
    and 0.006 m (``--ideal``); before the robust residual's silhouette rows used its
    secant (:mod:`bayestrack.render.gradient`) it stalled at 0.113 and 0.120 m (0.057
    and 0.037 m ideal), which is why the Gaussian loss was kept until then.

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    config : MapConfig, optional
        The settings.
    rng : numpy.random.Generator or int or None, optional
        Unused (the protocol's).
    """

    def __init__(self, model, config: MapConfig = MapConfig(), rng=None):
        self.engine = MapEngine(model, config)

    def run(self, frames, people: int | None = None):
        return self.engine.track(frames, people)

    def detect(self, frames, people: int | None = None):
        for f in frames:
            yield self.engine.fit(f, people)

    @staticmethod
    def independent_frames(config: MapConfig, detect: bool = False) -> bool:
        """Whether each frame's estimate depends on that frame alone (``detect`` is
        always cold; ``run`` without ``warm_start``), so frames may run in any order
        or process; identities then come from :meth:`linker` in frame order."""
        return detect or not config.warm_start

    @staticmethod
    def linker(config: MapConfig) -> Linker:
        """The :class:`Linker` that gives :meth:`run`'s estimates their identities."""
        return Linker(config.link_gate)


#: Where ``map``'s model differs from :class:`~bayestrack.models.ModelSpec`'s defaults
#: (the first paper's Gaussian loss): the robust loss, on a static rig as on a moving
#: one.  With the Gaussian loss a pixel the model's silhouette gets wrong costs
#: ``(B - d)^2 / sigma^2`` against the empty scene ``B``, so a body's foreground
#: outside its cylinder (arms, a broad torso, seen against a far background) is
#: explained by moving the person, or by a ghost beside it.  Through the command line
#: (``simulate --people 5 --frames 20``, 188 x 120, the sensor noise fitted from the
#: recording; seeds 0-15) the Gaussian loss gave MOTA 0.97-1.00 save 0.80 on seed 10
#: and MOTP 1.7-4.5 cm (over 4 cm on seeds 1 and 9); the robust one MOTA 1.00 save
#: 0.98 on seed 11 and MOTP 1.0-2.3 cm.  On a moving rig it matters more: at a few
#: metres the fit traded range for width, so a person broader than the one girth
#: (:meth:`MapEngine.fit_girth`) was drawn nearer, a narrower one farther, by range x
#: radius ratio, whatever the depth of their pixels said (round the loop, a 0.237 m
#: body at 4.1 m was placed 0.58 m too near, 1.59 m tall for 1.80, from the cold start
#: on, with the true odometry as with the noisy one), and a single frame has no empty
#: scene behind a person (the hole its static structure leaves is the 10 m depth cap),
#: so every such pixel cost about ``(10 - d)^2``.  The robust loss caps those pixels
#: and the body's depth sets the range: 0.05 m at 3.5-6 m, heights within 2 cm
#: (320x240, loop seed 1; MOTA in the README).  Its reported covariances take the
#: robust loss's ``n_eff`` (:func:`~bayestrack.models.tempering.loss_pixels`).
MAP_MODEL = {"observation.loss": "robust"}

METHOD = register(Method("map", "per-frame MAP by dogleg over an image pyramid "
                                "(generative depth model)", engine=MapAdapter,
                         config=MapConfig, roles=("detect", "track"), moving=True,
                         model_defaults=MAP_MODEL))
