"""Online tracking with a particle filter on the rendered likelihood
(track-before-detect, issue 5): method ``pf``.

No detector runs.  Each tracked person has a particle set over its state
``[x, y, vx, vy]`` moved by a constant-velocity model
(:class:`~bayestrack.tracking.motion.ConstantVelocityModel`), and the particles are
weighted with the joint likelihood of *all* people on the depth images of every
camera, so occlusion between people is part of the weights.

Why factored (partitioned) sampling and not a joint filter or an MCMC filter
----------------------------------------------------------------------------
A joint particle filter over K people samples a 4K-dimensional space: the number of
particles it needs grows exponentially with K.  Partitioned sampling (MacCormick &
Blake, IJCV 2000) updates one person at a time with the others held at their current
estimates, so the cost is K times that of one 4-D filter.  Its single approximation
is that one person's weights use the others' *estimates* instead of integrating over
them, harmless unless two people's uncertainties are both large and overlap.  It
suits the renderer exactly: :func:`~bayestrack.inference.particle_kernels.
price_candidates` renders the scene without the person once and then prices each
particle by casting only that person's rays (tens of microseconds), whereas an
MCMC-based filter (Khan, Balch & Dellaert, PAMI 2005) needs many sequential
single-person moves per frame, each a renderer ``propose`` plus accept/reject, to
mix, with no vectorisation over particles.  People are weighed best-seen first
(most pixels in the predicted synthetic image), MacCormick & Blake's order, so
people behind others are weighed against the occluders' updated positions.

Tempering
---------
The likelihood the filter weighs with is the scene model's, so it already carries
the one tempering factor of correlated pixels, :attr:`ObservationModel.tempering
<bayestrack.models.ObservationModel.tempering>` (tau, in every pixel's weight, as for
every other engine; issue 13, part 3).  That factor calibrates the information in an
image; it does not make the likelihood flat enough for 64 particles: thousands of
pixels make it so sharp (a 1 cm shift costs ~10^4 log units at 188x120 with tau = 1)
that one particle would take all the weight every frame.  So the particle weights
(only they) are further tempered by an exponent ``beta`` chosen per person and frame
so that a fraction ``survival_rate`` of the effective sample size survives
(Deutscher & Reid, IJCV 2005: the annealed particle filter's survival rate, with one
layer).  ``beta`` is a sampling device, not a second model of the noise: measured on
the realistic simulator it is 0.003-0.02 per frame, far below any tau the residuals'
correlation gives, and without it (``survival_rate=None``) the particle sets
collapse.  The existence probabilities below use the model's (tau-tempered)
likelihood, never ``beta``, so they claim no certainty ``beta`` would invent.  When
the likelihood is already flat enough, ``beta`` is 1 and the filter is the exact
Bayes filter; with ``survival_rate=None`` it always is (the linear-Gaussian check
uses that).

Existence, births and deaths
----------------------------
Each person has an existence probability ``r`` (the ``score`` column), a Bernoulli
filter: predicted ``r <- p_s r`` (``p_survival`` inside the area,
``p_survival_outside`` beyond it, where a person can walk out of every view, and
where no camera could see the person even with nobody else there, inside or behind
furniture in every view) and
updated with the Bayes factor of presence, ``logit r += log p(data | present) -
log p(data | absent)``, the model's likelihood (without ``beta``) averaged over the
predicted particles.  That factor is decisive (thousands of log units either way), so
it is clipped to ``max_log_evidence`` per frame and ``r`` to ``max_existence``: one bad
frame cannot decide, and a person who has left is deleted within a few frames.  A
person hidden behind others has a factor of one and keeps its ``r`` (one hidden by
furniture from every camera is not kept: people do not stand inside cabinets, and such
a track was a ghost for 56 frames of a realistic scene); one whose pixels
nobody shows, or someone else already explains, loses it.  Births are proposed at
peaks of the ground occupancy of the foreground not covered by the current synthetic
image (:meth:`RenderedLikelihood.birth_candidates`, issue 13, part 4: map's
add/remove scheme finds its candidates the same way), weighed like everyone else,
and kept when their updated ``r`` exceeds ``delete_existence``.  A birth's factor has
the right sign only if the shape fits: a child under the adults' 0.2 m cylinder had a
negative one at every height, so pf's bodies are as broad as their height makes them
(:data:`PF_MODEL`).
A track is reported (and
gets its public id, which it keeps) while ``r >= report_existence`` and its mean is
inside the area; it is deleted when ``r`` drops below ``delete_existence``.
Identities never change hands: there is no association step, each track's particles
follow their own person.

Weights, resampling and underflow
---------------------------------
Weights are kept as normalised logarithms.  Resampling uses filterpy's resamplers
(:func:`bayestrack.tracking.filter.resample`, systematic by default) when the
effective sample size falls below ``ess_threshold * N``, just before predicting, so
the reported mean and covariance come from the weighted particles.  If every weight
of a person is zero (non-finite log-likelihoods), its particles are drawn again from
the data near the prediction (:meth:`FactoredLikelihood.reinitialise`, the ground
occupancy for the renderer) and the event is recorded in :attr:`FactoredParticleFilter.
reinitialisations`.

Reported covariance
-------------------
The particles' spread is that of the likelihood raised to ``beta``: it says how flat
``beta`` made the likelihood, not how well the data place the person (read as a
covariance it covered 0.75-0.79 of the truth with its 50 % ellipses, 0.98-0.99 with
its 90 % ones, on the realistic simulator).  What each person reports (``sxx, sxy,
syy``) is instead calibrated the way every engine's covariance is, by the one model
of correlated pixels in :mod:`bayestrack.models.tempering` (its notes: "Per view"
and "Filtered"): a Kalman covariance carried beside the particles, predicted with
the motion model's ``F`` and ``Q`` and updated every frame with the person's
position information from its views at the particles' mean
(:func:`~bayestrack.models.tempering.view_covariance`, each view worth
``view_pixels`` pixels at the likelihood's loss, :func:`~bayestrack.models.tempering.
loss_pixels`, less the less of the person it shows), started at a birth from
``birth_std`` and ``velocity_std``.  The mean stays the particles'.  A person
whose views show nothing gets no information and its covariance grows with the
motion model's.  ``view_pixels=None``, or a likelihood that is not an image's
(:class:`GaussianLikelihood`, where the filter is the exact Bayes filter), reports
the particles' covariance.

Randomness: the filter owns one Generator (``rng``); every person's particle set gets
a spawned child; kernels are deterministic.
"""
from __future__ import annotations

import typing
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, make_dataclass, replace

import numpy as np

from bayestrack.errors import UsageError
from bayestrack.geometry import Area, Rig
from bayestrack.inference.base import FrameEstimate, Posterior
from bayestrack.inference.particle_kernels import tempering_exponent
from bayestrack.inference.particle_likelihood import (FactoredLikelihood, GaussianLikelihood,
                                                      RenderedLikelihood)
from bayestrack.methods import Method, register
from bayestrack.background import recording_backgrounds
from bayestrack.models.observation import ObservationModel
from bayestrack.models.priors import HeightPrior, ScenePrior
from bayestrack.models.scene import SceneModel, auto_level, subsample
from bayestrack.models.shape import GIRTH_SCALING, PersonShape
from bayestrack.models.tempering import (FILTERED_VIEW_PIXELS, SEEN_EXPONENT,
                                         camera_view_pixels, view_covariance)
from bayestrack.random import as_generator, spawn
from bayestrack.tracking.filter import RESAMPLERS, ParticleFilter, logsumexp, resample
from bayestrack.tracking.management import Track, TrackState
from bayestrack.tracking.motion import STATE_DIM, ConstantVelocityModel, MotionModel
from bayestrack.tracking.tracker import track_rows

__all__ = ["ParticleFilterConfig", "TargetParticles", "FactoredParticleFilter",
           "ParticleTracker", "FactoredLikelihood", "GaussianLikelihood",
           "RenderedLikelihood", "pyramid_model", "auto_level", "ParticleTrackerConfig",
           "RenderedLikelihoodConfig", "ParticleFilterAdapter", "PF_MODEL", "METHOD"]

#: Where ``pf``'s model differs from :class:`~bayestrack.models.spec.ModelSpec`'s
#: defaults.  The filter decides a birth, and keeps a person, by the sign of one
#: person's Bayes factor of presence, and children lost it (realistic simulator,
#: issue 13: 149 of the 197 misses of 8 enter-and-leave scenes were people under
#: 1.3 m); measured on the factor at the child's true position and
#: height, the model pf needs is
#:
#: - the robust loss, as the counting methods' (:data:`~bayestrack.models.spec.
#:   COUNTING_MODEL`): with the Gaussian one short people were never born;
#: - a girth that follows the height (:data:`~bayestrack.models.shape.GIRTH_SCALING`):
#:   with the adults' 0.2 m body radius at every height a child's cylinder overhangs
#:   the floor beside its narrow body on more pixels than the body explains (factor
#:   -50 to -500 log units on every frame).  Only pf: rjmcmc, which may explain any
#:   leftover pixels with a further person, then counts an arm or stereo noise as a
#:   narrow second person on the real recordings; pf's births need a peak of
#:   unexplained foreground ``min_separation`` from everyone tracked;
#: - the common distance weight (0.01), not the counting methods' 1: with 1, a child
#:   0.45 m from an adult pays 185 log units (188 x 120 images), more than its whole
#:   image is worth, and is deleted.  The weight of 1 keeps rjmcmc from splitting one
#:   broad person in two; pf proposes no splits (births only at peaks of foreground
#:   no one explains, at least ``min_separation`` from everyone tracked).
PF_MODEL = {"observation.loss": "robust", "shape.girth_scaling": GIRTH_SCALING}


@dataclass(frozen=True)
class ParticleFilterConfig:
    """Hyper-parameters of :class:`FactoredParticleFilter` (see the module docstring).

    ``n_particles`` per person (64: the accuracy figures of the tests and the
    benchmark); ``motion`` the constant-velocity model (acceleration density 1
    m^2/s^3, as the point-cloud tracker's); ``resampler`` one of filterpy's
    (``systematic``, ``stratified``, ``residual``, ``multinomial``), run when the ESS
    falls below ``ess_threshold * N``; ``survival_rate`` the tempering target (0.5,
    Deutscher & Reid's alpha), ``None`` for the untempered filter.  Births start with
    position spread ``birth_std`` (m, about the occupancy peak's bias from seeing
    only the near side of a body), velocity spread ``velocity_std`` (m/s) and
    existence ``birth_existence``; ``max_births`` per frame; ``max_targets`` caps the
    number of people (a known count).  Existence: ``p_survival`` per frame inside the
    area (0.99: occlusions of seconds cost little), ``p_survival_outside`` beyond it
    and where no camera could see the person with nobody else there (inside or
    behind furniture in every view: a track that drifts into a cabinet is hidden,
    its factor one, and with p_survival it stayed a ghost for 56 frames of a
    realistic scene),
    reported from ``report_existence``, deleted under ``delete_existence``, per-frame
    log Bayes factor clipped to ``max_log_evidence`` (3: a bad frame takes ``r`` from
    its cap ``max_existence`` = 0.999 to 0.98; four in a row delete the person).
    ``report_outside`` also reports people outside the area (ground truth only lists
    those inside).  With ``heights`` (and a likelihood that knows them) each particle
    carries the person's height (issue 19): drawn at birth around the data's height
    with ``height_birth_std`` metres, then nearly static, a random walk of
    ``height_walk`` metres per prediction.  With ``girth_range`` too (and a likelihood
    that knows girths) each particle also carries the person's *girth*, its body
    radius as a factor of the model's at its height: drawn at birth uniform on
    ``girth_range``, then static (a person's build does not change; ``girth_walk``, a
    random walk per prediction, is 0: with 0.02 a track's girth and height drifted
    together and lost their person, 14 false positives instead of 2 on 8 ideal
    enter-and-leave scenes).  The model's
    cylinder is one shape for everyone; real bodies (a child, a slim adult, arms at
    the sides or swinging) are narrower or broader, and a cylinder that overhangs the
    body prices the floor beside it as misfit.  With the girth a latent variable the
    Bayes factor of presence averages over it (the particles are draws from its prior
    at birth), so it no longer hinges on one radius: measured on the realistic
    simulator, the radius that fits best is 0.6-0.8 of the model's for adults and
    children alike, where the model's own gave children a negative factor.

    Parameters
    ----------
    n_particles : int, optional
        Particles per person.
    motion : bayestrack.tracking.motion.MotionModel, optional
        The motion model.
    resampler : str, optional
        A filterpy resampler's name.
    ess_threshold : float, optional
        Resampling threshold (share of ``n_particles``).
    survival_rate : float or None, optional
        The tempering target.
    velocity_std, birth_std : float, optional
        Births' velocity (m/s) and position (m) spreads.
    birth_existence : float, optional
        Births' existence probability.
    max_births : int, optional
        Births per frame.
    max_targets : int, optional
        Most people (a known count).
    p_survival, p_survival_outside : float, optional
        Survival per frame inside and outside the area.
    report_existence, delete_existence, max_existence : float, optional
        Existence thresholds and cap.
    max_log_evidence : float, optional
        Clip of the per-frame log Bayes factor.
    report_outside, heights : bool, optional
        As above.
    height_walk, height_birth_std : float, optional
        Height random walk and births' height spread, metres.
    girth_range : tuple of float or None, optional
        Births' girth range (body radius factors); ``None``: the model's radius.
    girth_walk : float, optional
        Girth random walk per prediction.
    view_pixels : float or None, optional
        ``n_eff`` of one view of a person in the reported covariance (module
        docstring, "Reported covariance"), at the Gaussian loss (times
        :func:`~bayestrack.models.tempering.loss_pixels`' worth under the robust one,
        as every engine's); ``None`` reports the particles' own covariance (what a
        likelihood without images always does).
    seen_exponent : float, optional
        The power of a view's seen share in that covariance, map's.
    """

    n_particles: int = 64
    motion: MotionModel = field(default_factory=ConstantVelocityModel)
    resampler: str = "systematic"
    ess_threshold: float = 0.5
    survival_rate: float | None = 0.5
    velocity_std: float = 0.5
    birth_std: float = 0.15
    birth_existence: float = 0.2
    max_births: int = 10
    max_targets: int | None = None
    p_survival: float = 0.99
    p_survival_outside: float = 0.7
    report_existence: float = 0.5
    delete_existence: float = 0.05
    max_log_evidence: float = 3.0
    max_existence: float = 0.999
    report_outside: bool = False
    heights: bool = True
    height_walk: float = 0.01
    height_birth_std: float = 0.05
    girth_range: tuple[float, float] | None = (0.5, 1.2)
    girth_walk: float = 0.0
    view_pixels: float | None = FILTERED_VIEW_PIXELS
    seen_exponent: float = SEEN_EXPONENT

    def __post_init__(self):
        if self.n_particles < 2:
            raise UsageError(f"n_particles must be at least 2, got {self.n_particles}",
                             field="n_particles")
        if self.resampler not in RESAMPLERS:
            raise UsageError(f"unknown resampler {self.resampler!r} (one of "
                             f"{', '.join(RESAMPLERS)})", field="resampler")
        if self.survival_rate is not None and not 0.0 < self.survival_rate <= 1.0:
            raise UsageError(f"survival_rate must lie in (0, 1], got {self.survival_rate}",
                             field="survival_rate")
        for name in ("p_survival", "p_survival_outside", "birth_existence", "max_existence"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise UsageError(f"{name} must lie in (0, 1]", field=name)
        if not 0.0 <= self.delete_existence < self.report_existence <= 1.0:
            raise UsageError("need 0 <= delete_existence < report_existence <= 1",
                             field="report_existence")
        if self.girth_range is not None and not 0.0 < self.girth_range[0] <= \
                self.girth_range[1]:
            raise UsageError(f"girth_range must be positive and increasing, got "
                             f"{self.girth_range}", field="girth_range")
        if self.max_targets is not None and self.max_targets < 0:
            raise UsageError(f"max_targets must not be negative, got {self.max_targets}",
                             field="max_targets")
        if self.view_pixels is not None and not self.view_pixels > 0:
            raise UsageError(f"view_pixels must be positive or None, got {self.view_pixels}",
                             field="view_pixels")
        if not self.seen_exponent >= 0:
            raise UsageError(f"seen_exponent must not be negative, got {self.seen_exponent}",
                             field="seen_exponent")


def _logit(p: float) -> float:
    p = min(max(p, 1e-12), 1.0 - 1e-12)
    return float(np.log(p) - np.log1p(-p))


def _sigmoid(a: float) -> float:
    return float(1.0 / (1.0 + np.exp(-a)))


class TargetParticles(ParticleFilter):
    """One person's particles: the point-cloud tracker's
    :class:`~bayestrack.tracking.filter.ParticleFilter` (state, motion, filterpy
    resampling, weighted mean and covariance), weighed with an external
    log-likelihood instead of a detection, resampling deferred to the next
    :meth:`predict` so the reported moments are those of the weighted set.

    ``heights`` (N,), when set, is each particle's height of the person: resampled
    with the particles and moved by a Gaussian walk of ``height_walk`` metres per
    prediction (a person's height barely changes; the walk keeps the particles
    diverse), within ``height_range``.  ``girths`` (N,), when set (with heights), is
    each particle's body radius factor, carried the same way with a walk of
    ``girth_walk`` within ``girth_range``."""

    heights: np.ndarray | None = None
    height_walk: float = 0.01
    height_range: tuple[float, float] = HeightPrior().range
    girths: np.ndarray | None = None
    girth_walk: float = 0.0
    girth_range: tuple[float, float] = (0.5, 1.2)
    #: whether some camera could see the person at the last weighing, with nobody
    #: else in the scene (most of the weight on such particles)
    seeable: bool = True
    #: (4, 4) the reported covariance of the state, carried beside the particles (the
    #: module docstring's "Reported covariance"); ``None``: the particles' is reported
    reported: np.ndarray | None = None
    #: the likelihood's slot the person was last committed to
    slot: int | None = None

    def predict(self, dt: float) -> None:
        # Weights are kept until the next prediction so that the reported mean and
        # covariance are those of the weighted posterior, then resampled here.
        self.resample_if_needed()
        super().predict(dt)
        if self.reported is not None:
            F = self.motion.transition_matrix(dt)
            self.reported = F @ self.reported @ F.T + self.motion.noise_covariance(dt)
        if self.heights is not None:
            self.heights = np.clip(self.heights + self.height_walk
                                   * self.rng.standard_normal(len(self.heights)),
                                   *self.height_range)
        if self.girths is not None:
            self.girths = np.clip(self.girths + self.girth_walk
                                  * self.rng.standard_normal(len(self.girths)),
                                  *self.girth_range)

    def resample_if_needed(self) -> bool:
        """The base class's resampling, with each particle's height carried along."""
        if self.heights is None:
            return super().resample_if_needed()
        if self.ess >= self.ess_threshold * self.n_particles:
            return False
        idx = resample(self.weights, self.rng, self.resampler)
        self.particles = self.particles[idx]
        self.heights = self.heights[idx]
        if self.girths is not None:
            self.girths = self.girths[idx]
        self.log_weights = np.full(self.n_particles, -np.log(self.n_particles))
        self.n_resamples += 1
        return True

    def inform(self, cov: np.ndarray, prior: np.ndarray) -> None:
        """Update the reported covariance with position information of covariance
        ``cov`` (2, 2), the Kalman update ``P - P H^T (H P H^T + cov)^-1 H P`` (the
        covariance form: a view that shows nothing has an ``cov`` of 10^12 and
        changes nothing); ``prior`` (4, 4) starts it where there is none yet."""
        P = np.asarray(prior, float) if self.reported is None else self.reported
        PH = P[:, :2]
        S = P[:2, :2] + np.asarray(cov, float)
        P = P - PH @ np.linalg.solve(S, PH.T)
        self.reported = 0.5 * (P + P.T)

    @property
    def position_cov(self) -> np.ndarray:
        """The reported position covariance (2, 2): the carried one where there is
        one, else the weighted particles'."""
        if self.reported is not None:
            return self.reported[:2, :2]
        return self.cov[:2, :2]

    @property
    def height(self) -> float:
        """The weighted mean height."""
        return float(self.weights @ self.heights)

    @property
    def girth(self) -> float | None:
        """The weighted mean girth (``None`` without girths)."""
        return None if self.girths is None else float(self.weights @ self.girths)

    @property
    def height_sd(self) -> float:
        return float(np.sqrt(max(self.weights @ (self.heights - self.height) ** 2, 0.0)))

    def update(self, z, R) -> None:  # pragma: no cover - not a detection tracker
        raise NotImplementedError("TargetParticles are weighed with reweight()")

    def reweight(self, loglik: np.ndarray, log_null: float, survival_rate: float | None
                 ) -> tuple[float, float] | None:
        """Multiply the weights by ``exp(beta * loglik)`` (``beta`` from
        :func:`tempering_exponent`, 1 without a ``survival_rate``) and return ``(beta,
        log Bayes factor of presence)``: ``log sum W exp(loglik) - log_null``, the
        untempered likelihood with the person present, averaged over the predicted
        particles, against absent.  ``None`` (weights untouched) when no particle has
        a finite log-likelihood."""
        loglik = np.ascontiguousarray(loglik, dtype=float)
        logw0 = np.ascontiguousarray(self.log_weights)
        ok = np.isfinite(loglik) & np.isfinite(logw0)
        every = bool(ok.all())  # the common case: no masks to apply (the same numbers)
        if not every and not ok.any():
            return None

        def kept(values, fill):
            return values if every else np.where(ok, values, fill)

        beta = 1.0
        if survival_rate is not None:
            beta = tempering_exponent(logw0 if every else np.ascontiguousarray(logw0[ok]),
                                      loglik if every else np.ascontiguousarray(loglik[ok]),
                                      survival_rate)
        ll = kept(loglik, 0.0)
        evidence = logsumexp(kept(logw0 + ll, -np.inf)) - log_null
        logw = kept(logw0 + beta * ll, -np.inf)
        total = logsumexp(logw)
        if not np.isfinite(total):
            return None
        self.log_weights = logw - total
        return beta, evidence


class FactoredParticleFilter:
    """Multi-person particle filter, one person weighed at a time (module docstring).

    Parameters
    ----------
    likelihood : FactoredLikelihood
        A :class:`FactoredLikelihood` (:class:`RenderedLikelihood` on depth images,
        :class:`GaussianLikelihood` for position measurements).
    config : ParticleFilterConfig, optional
        :class:`ParticleFilterConfig`.
    area : bayestrack.geometry.Area, optional
        The area people are reported in (``None``: everywhere).
    rng : numpy.random.Generator or int or None, optional
        Generator, seed or ``None``; each person's particles get a spawned child.
    observers : iterable of callable, optional
        Callables ``observer(frame, filter)`` run after every frame; per-frame
        statistics are also appended to :attr:`diagnostics`.
    """

    def __init__(self, likelihood: FactoredLikelihood,
                 config: ParticleFilterConfig = ParticleFilterConfig(),
                 area: Area | None = None, rng=None, observers: Iterable = ()):
        self.likelihood = likelihood
        self.config = config
        self.area = area
        self.rng = as_generator(rng)
        self.observers = list(observers)
        self.tracks: list[Track] = []
        self.diagnostics: list[dict] = []
        self.reinitialisations: list[tuple[int, int]] = []
        self._next_key = 0
        self._next_id = 0

    # -- people ---------------------------------------------------------------
    def _new_track(self, particles: np.ndarray, existence: float, frame: int,
                   heights: np.ndarray | None = None,
                   girths: np.ndarray | None = None) -> Track:
        c = self.config
        pf = TargetParticles(particles, motion=c.motion, rng=spawn(self.rng, 1)[0],
                             resampler=c.resampler, ess_threshold=c.ess_threshold)
        if heights is not None:
            pf.heights = np.asarray(heights, dtype=float)
            pf.height_walk = c.height_walk
            if girths is not None:
                pf.girths = np.asarray(girths, dtype=float)
                pf.girth_walk = c.girth_walk
                pf.girth_range = tuple(c.girth_range)
        self._next_key += 1
        track = Track(self._next_key, pf, frame, last_frame=frame, score=float(existence),
                      hits=0)
        self.tracks.append(track)
        return track

    def add_target(self, mean: np.ndarray, cov: np.ndarray, frame: int = 0,
                   existence: float = 1.0) -> Track:
        """Start tracking a person known to be at ``N(mean, cov)`` (state of 4)."""
        particles = self.rng.multivariate_normal(np.asarray(mean, float),
                                                 np.asarray(cov, float),
                                                 size=self.config.n_particles,
                                                 method="cholesky")
        return self._new_track(particles, existence, frame)

    def _inside(self, xy: np.ndarray) -> bool:
        return self.area is None or bool(self.area.contains(xy))

    def _existence(self, r: float, evidence: float) -> float:
        return min(_sigmoid(_logit(r) + evidence), self.config.max_existence)

    def _birth_particles(self, xy: np.ndarray) -> np.ndarray:
        c = self.config
        p = np.zeros((c.n_particles, STATE_DIM))
        p[:, :2] = xy + c.birth_std * self.rng.standard_normal((c.n_particles, 2))
        p[:, 2:] = c.velocity_std * self.rng.standard_normal((c.n_particles, 2))
        return p

    def _birth_heights(self, xy: np.ndarray) -> np.ndarray | None:
        """Particle heights of a person born at ``xy``: around the data's height
        there (``None`` without heights)."""
        c = self.config
        h = self.likelihood.birth_height(xy) if c.heights else None
        if h is None:
            return None
        return np.clip(h + c.height_birth_std * self.rng.standard_normal(c.n_particles),
                       *TargetParticles.height_range)

    def _birth_girths(self, heights: np.ndarray | None) -> np.ndarray | None:
        """Particle girths of a new person: its prior, uniform on ``girth_range``
        (``None`` without heights, a girth range or a likelihood that knows girths)."""
        c = self.config
        if heights is None or c.girth_range is None or not self.likelihood.knows_girth:
            return None
        return self.rng.uniform(*c.girth_range, size=c.n_particles)

    def _weigh(self, track: Track, slot: int, frame: int, stats: dict) -> float:
        """Weigh one person's particles; the clipped log-evidence of presence."""
        pf = track.filter
        L = self.likelihood
        loglik, log_null = _weigh_with(L, slot, pf)
        out = pf.reweight(loglik, log_null, self.config.survival_rate)
        if out is None:
            # Every weight underflowed: start the person again from the data.
            self.reinitialisations.append((frame, track.key))
            stats["reinitialised"].append(track.key)
            pf.reported = None  # the person starts again, and so does its covariance
            near = pf.position.copy() if np.all(np.isfinite(pf.position)) else \
                np.nanmean(pf.particles[:, :2], axis=0)
            n = pf.n_particles
            pf.particles[:, :2] = L.reinitialise(pf.rng, n, near)
            pf.particles[:, 2:] = self.config.velocity_std * pf.rng.standard_normal((n, 2))
            pf.log_weights = np.full(n, -np.log(n))
            loglik, log_null = _weigh_with(L, slot, pf)
            out = pf.reweight(loglik, log_null, self.config.survival_rate)
            if out is None:
                return 0.0
        beta, evidence = out
        seeable = L.seeable()
        if seeable is not None:
            pf.seeable = bool(pf.weights @ seeable >= 0.5)
        stats["beta"].append(beta)
        stats["ess"].append(pf.ess)
        m = self.config.max_log_evidence
        return float(np.clip(evidence, -m, m))

    # -- one frame ------------------------------------------------------------
    def step(self, data, frame: int, dt: float | None) -> list[dict]:
        """Advance to ``frame`` (``dt`` seconds after the previous one; ``None`` for
        the first frame) with that frame's ``data``; rows of the reported people."""
        c = self.config
        L = self.likelihood
        stats = {"frame": int(frame), "births": 0, "deaths": 0, "reinitialised": [],
                 "beta": [], "ess": []}
        alive = [t for t in self.tracks if t.alive]
        if dt is not None and dt > 0:
            for t in alive:
                ps = c.p_survival if t.filter.seeable and self._inside(t.filter.position) \
                    else c.p_survival_outside
                t.score *= ps
                t.filter.predict(dt)
        with_h = bool(alive) and all(t.filter.heights is not None for t in alive)
        positions = np.array([t.filter.position for t in alive]).reshape(-1, 2)
        with_g = with_h and all(t.filter.girths is not None for t in alive)
        if with_g:
            L.begin(data, positions, np.array([t.filter.height for t in alive]),
                    np.array([t.filter.girth for t in alive]))
        elif with_h:
            L.begin(data, positions, np.array([t.filter.height for t in alive]))
        else:  # a likelihood without heights keeps the two-argument contract
            L.begin(data, positions)
        for slot in L.order(len(alive)):
            t = alive[slot]
            evidence = self._weigh(t, slot, frame, stats)
            t.score = self._existence(t.score, evidence)
            _commit(L, slot, t)
        for slot, t in enumerate(alive):
            if t.score < c.delete_existence:
                t.state = TrackState.DELETED
                L.remove(slot)
                stats["deaths"] += 1
        self._births(frame, stats)
        self._inform([t for t in self.tracks if t.alive])
        for t in self.tracks:
            if not t.alive:
                continue
            if t.score >= c.report_existence and (c.report_outside
                                                   or self._inside(t.filter.position)):
                if t.id is None:
                    t.id = self._next_id
                    self._next_id += 1
                t.state = TrackState.CONFIRMED
                t.hits += 1
                t.last_frame = frame
            else:
                t.state = TrackState.LOST if t.id is not None else TrackState.TENTATIVE
        self.tracks = [t for t in self.tracks if t.alive]
        stats["n_tracks"] = len(self.tracks)
        stats["n_reported"] = sum(t.reported for t in self.tracks)
        self.diagnostics.append(stats)
        for observer in self.observers:
            observer(frame, self)
        rows = track_rows(self.tracks, c.max_targets)
        by_id = {t.id: t for t in self.tracks if t.id is not None}
        with_h = [row for row in rows if by_id[row["id"]].filter.heights is not None]
        for row in with_h:
            pf = by_id[row["id"]].filter
            row["height"] = pf.height
            row["sh"] = pf.height_sd
        # the heights reported are those the data measure, as every engine's
        # (report_statures): the particles' are the model shape's, biased low
        measured = L.statures(np.array([[r["x"], r["y"]] for r in with_h]).reshape(-1, 2)) \
            if with_h else None
        if measured is not None:
            for row, h, sd in zip(with_h, *measured):
                row["height"], row["sh"] = float(h), float(sd)
        return rows

    def _inform(self, alive: list[Track]) -> None:
        """Update each living person's reported covariance with its views' position
        information at the particles' means (module docstring, "Reported
        covariance"); nothing without ``view_pixels`` or a likelihood of images."""
        c = self.config
        if c.view_pixels is None or not alive:
            return
        pfs = [t.filter for t in alive]
        positions = np.array([pf.position for pf in pfs]).reshape(-1, 2)
        heights = np.array([pf.height for pf in pfs]) \
            if all(pf.heights is not None for pf in pfs) else None
        girths = np.array([pf.girth for pf in pfs]) \
            if heights is not None and all(pf.girths is not None for pf in pfs) else None
        # every living person was committed this frame, in its slot: no new render
        info = self.likelihood.view_information(positions, heights, girths,
                                                [pf.slot for pf in pfs])
        if info is None:
            return
        views, prior, pixels, seen, cameras, om = info
        # as map's: n_eff at the likelihood's loss and the images' focal length; the
        # position's covariance, marginal over the height where the state has one
        cov = view_covariance(views, prior, pixels, seen,
                              camera_view_pixels(c.view_pixels, om.loss, cameras),
                              om.tempering, c.seen_exponent)[:, :2, :2]
        start = np.diag([c.birth_std ** 2] * 2 + [c.velocity_std ** 2] * 2)
        for pf, C in zip(pfs, cov):
            pf.inform(C, start)

    def _births(self, frame: int, stats: dict) -> None:
        c = self.config
        L = self.likelihood
        room = c.max_births
        if c.max_targets is not None:
            room = min(room, c.max_targets - sum(t.alive for t in self.tracks))
        if room <= 0:
            return
        for xy in L.birth_candidates(room):
            slot = L.free_slot()
            if slot < 0:
                break
            heights = self._birth_heights(xy)
            track = self._new_track(self._birth_particles(xy), c.birth_existence, frame,
                                    heights, self._birth_girths(heights))
            evidence = self._weigh(track, slot, frame, stats)
            track.score = self._existence(track.score, evidence)
            if track.score < c.delete_existence:
                track.state = TrackState.DELETED
                continue
            _commit(L, slot, track)
            stats["births"] += 1


def _weigh_with(L, slot: int, pf: TargetParticles):
    """``L.weigh`` of the particles, with their heights (and girths) when they carry
    them."""
    if pf.heights is None:
        return L.weigh(slot, pf.particles[:, :2])
    if pf.girths is None:
        return L.weigh(slot, pf.particles[:, :2], pf.heights)
    return L.weigh(slot, pf.particles[:, :2], pf.heights, pf.girths)


def _commit(L, slot: int, track: Track) -> None:
    pf = track.filter
    pf.slot = slot
    if pf.heights is None:
        L.commit(slot, pf.position)
    elif pf.girths is None:
        L.commit(slot, pf.position, pf.height)
    else:
        L.commit(slot, pf.position, pf.height, pf.girth)


# -- the depth-image tracker ------------------------------------------------------
def pyramid_model(rig: Rig, backgrounds: Sequence[np.ndarray | None], level: int = 1,
                  shape: PersonShape = PersonShape(),
                  observation: ObservationModel = ObservationModel(),
                  prior: ScenePrior = ScenePrior(), motion=None) -> SceneModel:
    """The scene model of ``rig`` seen at pyramid level ``level`` (images subsampled
    by ``2^level``), with full-resolution ``backgrounds`` subsampled to match; on a
    moving rig (``motion``, a :class:`~bayestrack.models.moving.RigMotion`) posed
    per frame with that frame's empty scene.

    Parameters
    ----------
    rig : bayestrack.geometry.Rig
        The cameras.
    backgrounds : sequence of numpy.ndarray or None
        Per-camera full-resolution background depth.
    level : int, optional
        The pyramid level, not negative.
    shape : bayestrack.models.PersonShape, optional
        The person geometry.
    observation : bayestrack.models.ObservationModel, optional
        The depth likelihood.
    prior : bayestrack.models.ScenePrior, optional
        The scene priors.
    motion : bayestrack.models.moving.RigMotion, optional
        The rig's motion on a moving rig.

    Returns
    -------
    bayestrack.models.SceneModel
        The model at ``level``.

    Raises
    ------
    bayestrack.errors.UsageError
        If ``level`` is negative.
    """
    if level < 0:
        raise UsageError(f"level must not be negative, got {level}", field="level")
    return SceneModel(rig, shape, observation, prior, backgrounds,
                      motion=motion).at_level(level)


class ParticleTracker:
    """Track-before-detect on depth frames: a :class:`FactoredParticleFilter` with
    the :class:`RenderedLikelihood` of a scene model at pyramid ``level``.

    ``level=None`` picks :func:`auto_level`: images about 100 pixels wide (94x60 for
    376x240 cameras), where a person still covers ~100 pixels per camera, position
    errors stay at a few centimetres (the figures of tests/test_particle_sim.py) and
    64 particles for each of 10 people run at video rate on one core.  The default
    observation model is the scene model's ``robust`` loss: with the Gaussian one a
    person shorter than the model shape costs more where the model draws a head
    over the floor than it gains on the body, so short people were never born.
    ``likelihood_options`` go to :class:`RenderedLikelihood`.

    Parameters
    ----------
    rig : bayestrack.geometry.Rig
        The cameras.
    backgrounds : sequence of numpy.ndarray or None
        Per-camera full-resolution background depth.
    config : ParticleFilterConfig, optional
        The filter's settings.
    level : int, optional
        The pyramid level (default :func:`auto_level`).
    shape : bayestrack.models.PersonShape, optional
        The person geometry (default: the girth following the height, as
        :data:`PF_MODEL`).
    observation : bayestrack.models.ObservationModel, optional
        The depth likelihood (default: the robust loss).
    prior : bayestrack.models.ScenePrior, optional
        The scene priors.
    rng : numpy.random.Generator or int or None, optional
        The filter's generator.
    likelihood_options : dict, optional
        Keyword options of :class:`RenderedLikelihood`.
    observers : iterable of callable, optional
        ``observer(frame, filter)`` after every frame.
    motion : bayestrack.models.moving.RigMotion, optional
        A moving rig's per-frame poses.
    """

    def __init__(self, rig: Rig, backgrounds: Sequence[np.ndarray | None],
                 config: ParticleFilterConfig = ParticleFilterConfig(),
                 level: int | None = None,
                 shape: PersonShape = PersonShape(girth_scaling=GIRTH_SCALING),
                 observation: ObservationModel = ObservationModel(loss="robust"),
                 prior: ScenePrior = ScenePrior(), rng=None,
                 likelihood_options: dict | None = None, observers: Iterable = (),
                 motion=None):
        self.rig = rig
        self.level = auto_level(rig) if level is None else int(level)
        self.model = pyramid_model(rig, backgrounds, self.level, shape, observation, prior,
                                   motion)
        capacity = max(prior.max_people, (config.max_targets or 0) + config.max_births)
        self.likelihood = RenderedLikelihood(self.model, capacity=capacity,
                                             **(likelihood_options or {}))
        self.filter = FactoredParticleFilter(self.likelihood, config, rig.area, rng, observers)
        self.last_frame: int | None = None

    @classmethod
    def from_recording(cls, rec, config: ParticleFilterConfig = ParticleFilterConfig(),
                       **kwargs) -> "ParticleTracker":
        """The tracker of a recording: its rig, and each camera's empty scene as
        :func:`~bayestrack.background.recording_backgrounds` finds it."""
        return cls(rec.rig, recording_backgrounds(rec), config, **kwargs)

    @property
    def tracks(self) -> list[Track]:
        return self.filter.tracks

    @property
    def diagnostics(self) -> list[dict]:
        return self.filter.diagnostics

    def step(self, frame: int, depths: Sequence[np.ndarray | None]) -> list[dict]:
        """Advance to ``frame`` with each camera's full-resolution depth in metres
        (``None`` for a camera without a frame, which then contributes nothing)."""
        if self.last_frame is not None and frame <= self.last_frame:
            raise UsageError(f"frames must increase: {frame} after {self.last_frame}",
                             field="frame")
        dt = None if self.last_frame is None else (frame - self.last_frame) / self.rig.fps
        self.last_frame = frame
        self.model.pose(frame)  # a moving rig: this frame's cameras and empty scene
        obs = self.model.observe([subsample(d, self.level) for d in depths])
        return self.filter.step(obs, frame, dt)

    def track(self, rec, frames: Iterable[int]) -> Iterator[tuple[int, list[dict]]]:
        """``(frame, rows)`` for each of ``frames`` of ``rec``."""
        for frame in frames:
            yield frame, self.step(frame, rec.depth_frame(frame))


def _likelihood_config():
    # The RenderedLikelihood's keyword options as a declared (frozen) dataclass, read
    # from its signature so that an option added there is a setting at once.
    import inspect

    hints = typing.get_type_hints(RenderedLikelihood.__init__)
    params = [p for p in inspect.signature(RenderedLikelihood.__init__).parameters.values()
              if p.name not in ("self", "model", "capacity")]
    cls = make_dataclass("RenderedLikelihoodConfig",
                         [(p.name, hints.get(p.name, object), field(default=p.default))
                          for p in params], frozen=True)
    cls.__module__ = __name__  # so that it pickles (to Dask workers) by reference
    cls.__doc__ = "The keyword options of :class:`RenderedLikelihood`, with its defaults."
    return cls


#: The options of :class:`RenderedLikelihood` (its keyword arguments and defaults).
RenderedLikelihoodConfig = _likelihood_config()


@dataclass(frozen=True)
class ParticleTrackerConfig:
    """Settings of the ``pf`` method: ``filter`` (:class:`ParticleFilterConfig`),
    the likelihood's pyramid ``level`` (``None``: :func:`auto_level`) and the
    :class:`RenderedLikelihood` options ``likelihood``.

    Parameters
    ----------
    filter : ParticleFilterConfig, optional
        The filter's settings.
    level : int, optional
        The pyramid level.
    likelihood : RenderedLikelihoodConfig, optional
        The likelihood's options.
    """

    filter: ParticleFilterConfig = field(default_factory=ParticleFilterConfig)
    level: int | None = None
    likelihood: RenderedLikelihoodConfig = field(default_factory=RenderedLikelihoodConfig)

    def __post_init__(self):
        if self.level is not None and self.level < 0:
            raise UsageError(f"level must not be negative, got {self.level}", field="level")


class ParticleFilterAdapter:
    """The ``pf`` method's :class:`~bayestrack.inference.base.Engine`: a
    :class:`ParticleTracker` on the scene model's rig, backgrounds, shape,
    observation model and prior; ``people`` caps the people tracked and reported
    (``max_targets``).  The posterior part holds the frame's filter statistics (ESS
    and tempering exponent per person, births, deaths).  The model's defaults are the
    counting methods' (:data:`~bayestrack.models.spec.COUNTING_MODEL`): the robust
    loss (see :class:`ParticleTracker`: with the Gaussian one short people were never
    born), but a girth that follows the height and the common distance weight
    (:data:`PF_MODEL`: children are born and kept).

    Parameters
    ----------
    model : bayestrack.models.SceneModel
        The posterior.
    config : ParticleTrackerConfig, optional
        The settings.
    rng : numpy.random.Generator or int or None, optional
        The filter's generator.
    """

    def __init__(self, model: SceneModel, config: ParticleTrackerConfig = ParticleTrackerConfig(),
                 rng=None):
        self.model = model
        self.config = config
        self.rng = as_generator(rng)

    def run(self, frames, people: int | None = None):
        m, cfg = self.model, self.config
        filter_cfg = cfg.filter if people is None else \
            replace(cfg.filter, max_targets=int(people))
        tracker = ParticleTracker(m.rig, m.backgrounds, filter_cfg, level=cfg.level,
                                  shape=m.shape, observation=m.observation_model,
                                  prior=m.prior, rng=self.rng,
                                  likelihood_options=asdict(cfg.likelihood),
                                  motion=m.motion)
        for frame, rows in tracker.track(m.recording, frames):
            positions = np.array([[r["x"], r["y"]] for r in rows]).reshape(-1, 2)
            cov = np.array([[[r["sxx"], r["sxy"]], [r["sxy"], r["syy"]]] for r in rows])
            with_heights = bool(rows) and all("height" in r for r in rows)
            heights = [r["height"] for r in rows] if with_heights else None
            height_sd = [r.get("sh", np.nan) for r in rows] if with_heights else None
            yield FrameEstimate(frame, positions, [r["id"] for r in rows], cov.reshape(-1, 2, 2),
                                [r["score"] for r in rows], heights=heights,
                                height_sd=height_sd,
                                posterior=Posterior(diagnostics=tracker.diagnostics[-1]))


METHOD = register(Method(
    name="pf",
    description="particle filter on the rendered depth likelihood (track-before-detect, "
                "partitioned sampling, existence probabilities, births from unexplained "
                "foreground)",
    engine=ParticleFilterAdapter, config=ParticleTrackerConfig,
    model_defaults=PF_MODEL, moving=True))
