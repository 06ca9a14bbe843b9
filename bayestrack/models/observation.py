"""The observation model: what a depth camera's image says about people.

Each camera's raw z-depth ``D`` is compared with the depth ``B`` of the empty scene
(``background.png`` or an estimate from the recording).  A pixel is *foreground* when
it is nearer than the background by more than the sensor's noise allows; the
foreground image ``F`` keeps ``D`` there and ``B`` elsewhere.  The synthetic image of a
configuration is ``S = min(person depth, B)``, so observed and synthetic images agree on
what "no person" means (the background value) and background clutter, which never
differs from ``B``, costs nothing.  Pixels without a measurement (0, non-finite) and
cameras without a frame are left out of the likelihood (weight 0).

Likelihood (paper eqs. 2-3): pixels independent across all cameras, Gaussian on
``F - S`` with standard deviation ``sigma``; or, for real sensors, the robust variant:
a mixture of that Gaussian (weight ``1 - outlier_fraction``) and a uniform outlier
density over ``depth_range`` metres, which caps the cost of pixels the model cannot
explain (reflections, a person's arms, mixed pixels at edges).

Sensor noise: per camera ``sd(z) = a + b z^2`` (:class:`~bayestrack.models.noise_fit.SensorNoise`,
fitted from the recording or fixed by rig.yaml, see :mod:`bayestrack.models.noise_fit`)
adds to ``sigma`` in quadrature and widens the foreground margin by ``3 sd(z)``; the
margin takes ``z`` of the empty scene; the likelihood's noise takes the empty scene's
too (``noise_depth="empty"``, the default) or where the pixel's ray enters the space a
person can fill (``"person"``, :func:`person_entry_depth`), or nowhere (``"none"``:
``sigma`` alone), and for a foreground pixel with ``noise_at_reading`` the depth it
reads.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from bayestrack.models.noise_fit import SensorNoise
from bayestrack.render import kernels
from bayestrack.render.pack import CameraPack

__all__ = ["ObservationModel", "Observation", "empty_scene_depth", "person_entry_depth"]

#: How far (m) a person's body may reach beyond the area's border: the box prior
#: lets a person stand a little outside it, and a body is about 0.3 m in radius.
PERSON_BOX_MARGIN = 0.5

#: The top (m) of the tallest person the models look for (the detectors' 2.3 m).
PERSON_BOX_HEIGHT = 2.3

#: Where the likelihood takes a pixel's sensor noise (:class:`ObservationModel`).
NOISE_DEPTHS = ("person", "empty", "none")


def empty_scene_depth(pack: CameraPack, backgrounds: Sequence[np.ndarray | None],
                      max_range: float) -> np.ndarray:
    """Flat depth of the empty scene: the background where it was measured, the ground
    plane elsewhere, capped at ``max_range``.

    Parameters
    ----------
    pack : bayestrack.render.CameraPack
        The cameras.
    backgrounds : sequence of numpy.ndarray or None
        Per-camera background depth.
    max_range : float
        Cap, metres.

    Returns
    -------
    numpy.ndarray
        Flat depth.
    """
    ground = np.concatenate([c.ground_depth().ravel() for c in pack.cameras])
    bg = pack.flatten(backgrounds, fill=0.0)
    known = np.isfinite(bg) & (bg > 0)
    return np.minimum(np.where(known, bg, ground), max_range)


def person_entry_depth(pack: CameraPack, area, margin: float = PERSON_BOX_MARGIN,
                       height: float = PERSON_BOX_HEIGHT) -> np.ndarray:
    """Flat per pixel, the z-depth at which its ray enters the box a person can fill:
    the area widened by ``margin`` on every side, from the ground to ``height`` (0
    for a camera inside it; NaN where the ray misses the box).

    Parameters
    ----------
    pack : bayestrack.render.CameraPack
        The cameras (posed, for a moving rig).
    area : bayestrack.geometry.Area
        The observed area.
    margin : float, optional
        How far a body reaches beyond the area, metres.
    height : float, optional
        The box's top, metres.

    Returns
    -------
    numpy.ndarray
        (pixels,) z-depths, metres.
    """
    rays = pack.rays
    centers = np.repeat(pack.centers, np.diff(pack.offsets), axis=0)
    lo = np.array([area.xmin - margin, area.ymin - margin, 0.0])
    hi = np.array([area.xmax + margin, area.ymax + margin, height])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = (lo - centers) / rays
        t_hi = (hi - centers) / rays
    # a ray parallel to a slab is inside it for every depth, or for none
    parallel = rays == 0
    inside = (centers >= lo) & (centers <= hi)
    near = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t_lo, t_hi))
    far = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t_lo, t_hi))
    enter, leave = np.maximum(near.max(axis=1), 0.0), far.min(axis=1)
    return np.where(leave > enter, enter, np.nan)


@dataclass(frozen=True)
class ObservationModel:
    """Noise and foreground parameters of the depth likelihood.

    ``sigma`` (m) is the depth noise standard deviation of the Gaussian likelihood;
    ``noise_z2`` adds stereo noise growing with the square of depth
    (``sd = sqrt(sigma^2 + (noise_z2 z^2)^2)``).  A pixel is foreground when it is
    nearer than the background by more than ``fg_threshold`` metres plus three times
    its noise.  ``loss`` is ``"gaussian"`` or ``"robust"``.

    ``sensor`` holds per camera a :class:`SensorNoise` (or ``None``); a camera with
    one uses its ``a + b z^2`` instead of ``noise_z2 z^2`` and its fitted foreground
    margin where that is larger than ``fg_threshold``.  ``estimate_noise``: let
    :meth:`SceneModel.from_recording <bayestrack.models.SceneModel.from_recording>`
    fit ``sensor`` from the recording when it is not given.

    ``tempering`` is the one effective-sample-size factor tau in (0, 1] that accounts
    for correlated pixels (derivation in :mod:`bayestrack.models.tempering`): it
    multiplies every pixel's weight, so the log-likelihood every engine sees (map,
    batch, ensemble, rjmcmc, pf) is tau times the independent-pixel one and a
    Laplace covariance is 1/tau times larger.  1 is the untempered likelihood.  (For
    the robust loss scaling the weights tempers the Gaussian inlier part; the outlier
    floor ``kappa`` stays, so a pixel's cost is still capped.)

    ``noise_depth``: the depth the likelihood's sensor noise of a pixel is taken at
    (the foreground test keeps the empty scene's: it asks whether a reading left the
    empty scene).  ``"empty"`` (the default): the empty scene's depth, what lies
    behind a person there.  Against a far wall or the floor beyond the area a
    depth-dependent sensor's noise discounts that side of a person's edge (up to
    tenfold on the simulator), and the fit slides onto the cheaper side: with the
    noise fitted from a recording (the simulator's 0.002 + 0.0025 z^2; 20 frames, 5
    people, 188 x 120) map's median error is 2.50, 2.33, 1.82 and 1.90 cm on seeds
    1, 2, 3 and 6, against 1.45, 1.14, 1.00 and 1.70 with the noise not fitted.
    ``"person"``: where the pixel's ray enters the space a person can fill
    (:func:`person_entry_depth`), which depends on the ray alone, so both sides of an
    edge weigh alike: 1.43, 1.30, 0.99 and 1.62 cm (at the depth where the ray
    leaves that space 2.23, 2.09, 1.40; at its middle 1.67, 1.56, 1.29, 1.55).  Not
    the default: through the command line (seeds 0-7, the same recordings) it
    lowers map's MOTP from 2.0-4.5 cm to 1.3-3.7, but the foreground a body leaves
    outside its model's cylinder, seen against a far background (reading 1-2.4 m
    nearer than the empty scene), then weighs up to ten times more, and on seed 1
    map kept a 0.9 m ghost beside the cabinet for 9 frames to explain it (removing
    it costs 6,338 nats against 743 at the empty scene's depth; MOTA 0.90 against
    0.97), and pf's IDF1 fell on four seeds of eight (0.92-1.00 to 0.83-1.00).  A
    foreground test against the nearest empty-scene depth of each pixel's 3 x 3
    neighbours (against flying pixels at furniture edges) left the ghost as it was.
    A camera inside that space (a robot's, 1.2 m up in the corridor it watches) has
    entry depth 0: its pixels then take the sensor's noise at 0 m, not measured.
    ``"none"``: nowhere, every pixel weighs ``sigma``'s, and the sensor's noise sets
    the foreground margin only.  A person's errors are mostly the shape bias its
    view's pixels share, which the sensor's noise does not change
    (:mod:`bayestrack.models.tempering`, "Reference noise"), and weighing an oblique
    camera's far pixels at a fifth leans the fit on the near views.  For map
    (robust loss) it makes the fitted noise cost nothing: median error 1.24 cm
    against 1.27 with the noise not fitted and 1.49 at the empty scene's depth (188
    x 120, seeds 1-3).  Through the command line (376 x 240, 20 frames) MOTP is
    better on 29 of 31 recordings (5 people, seeds 0-15: 1.51 to 1.28 cm mean on
    0-7; crowds, 0-7: 1.65 to 1.39; entering and leaving, 0-7).  Not the default,
    for the same reason as ``"person"``: a child's and an edge walker's removal
    evidence shrinks (the robust loss caps the cost of their foreground left
    unexplained, whatever its weight, while the cost of their explained pixels grows
    with it), and map lost them for a few frames on 3 of 24 recordings (MOTA 1.00 to
    0.94 on 5 people seed 15, 0.97 to 0.94 and 0.98 to 0.97 entering and leaving
    seeds 0 and 2).

    ``noise_at_reading``: the sensor noise of a foreground pixel (in the likelihood's
    weight) at the depth it reads, the surface in front of the camera, instead of at
    the empty scene's depth behind it.  A stereo reading's error grows with the depth
    of what it measures, so the empty scene's depth overstates it on people: on
    oak-topview (one camera 2.75 m above the floor, ``b = 0.0166``) a person's top at
    1.0-1.3 m has sd 0.02-0.03 m, not the floor's 0.125 m (0.057 against 0.135 with
    ``sigma``), and a model surface 0.25-0.3 m off a reading passed as 2 sd where it
    is 5.  The foreground test keeps the empty scene's noise (it asks whether a
    reading left the empty scene).  Off by default here; ``rjmcmc``'s model turns it
    on, measured in the comment above :data:`~bayestrack.inference.rjmcmc.RJMCMC_MODEL`.

    ``stature_sd``: a person's height (stature) is observed as the top of the
    foreground over them (:meth:`SceneModel.statures
    <bayestrack.models.SceneModel.statures>`: the head's crown, seen by any camera),
    with this sd; every engine reports that as the person's height, and the height of
    the model's shape that the depth fit finds (the state's ``h``) is a shape
    parameter only.  The cylinder is wider than a real torso and head, so the depth
    fit lowers ``h`` to show the floor around a person: on realistic simulations
    (articulated people) its median error is 5-11 cm for adults and 18-33 cm for
    children, all engines biased low, where the crown's is 0.2-0.6 cm, its errors'
    RMS 0.2-0.4 of the 2 cm sd save where a person is misplaced or hidden
    (``benchmarks/bench_height_error.py``).  ``None`` reports the fitted ``h``.

    Parameters
    ----------
    sigma : float, optional
        Depth noise standard deviation, metres.
    noise_z2 : float, optional
        Stereo noise coefficient, 1/m.
    fg_threshold : float, optional
        Foreground margin, metres.
    loss : {"gaussian", "robust"}, optional
        The per-pixel loss.
    outlier_fraction : float, optional
        The robust loss's share of outlier pixels.
    depth_range : float, optional
        Farthest valid depth, metres.
    sensor : tuple of SensorNoise or None, optional
        Per-camera noise.
    estimate_noise : bool, optional
        Fit ``sensor`` from the recording when not given.
    noise_depth : {"person", "empty", "none"}, optional
        Where the likelihood takes a pixel's sensor noise.
    noise_at_reading : bool, optional
        A foreground pixel's sensor noise at the depth it reads.
    tempering : float, optional
        The factor tau in (0, 1].
    stature_sd : float or None, optional
        Standard deviation of the observed top of a person, metres; ``None``: report
        the fitted shape height.
    """

    sigma: float = 0.05
    noise_z2: float = 0.0
    fg_threshold: float = 0.1
    loss: str = "gaussian"
    outlier_fraction: float = 0.05
    depth_range: float = 10.0
    sensor: tuple[SensorNoise | None, ...] | None = None
    estimate_noise: bool = True
    noise_depth: str = "empty"
    noise_at_reading: bool = False
    tempering: float = 1.0
    stature_sd: float | None = 0.02

    def __post_init__(self):
        if self.stature_sd is not None and not self.stature_sd > 0:
            raise ValueError("ObservationModel.stature_sd must be positive or None")
        if not 0 < self.tempering <= 1:
            raise ValueError("ObservationModel.tempering must be in (0, 1]")
        if not self.sigma > 0:
            raise ValueError("ObservationModel.sigma must be positive")
        if self.loss not in ("gaussian", "robust"):
            raise ValueError("ObservationModel.loss must be 'gaussian' or 'robust'")
        if not 0 <= self.outlier_fraction < 1:
            raise ValueError("ObservationModel.outlier_fraction must be in [0, 1)")
        if self.noise_depth not in NOISE_DEPTHS:
            raise ValueError(f"ObservationModel.noise_depth must be one of "
                             f"{', '.join(map(repr, NOISE_DEPTHS))}, got {self.noise_depth!r}")

    @property
    def loss_code(self) -> int:
        return kernels.LOSS_GAUSSIAN if self.loss == "gaussian" else kernels.LOSS_ROBUST

    @property
    def energy_scale(self) -> float:
        """``2 sigma^2``: converts the paper's m^2 energies to log-probability units."""
        return 2.0 * self.sigma ** 2

    def kappa(self) -> float:
        """Outlier term of the robust cost relative to the Gaussian's peak density
        (see ``kernels.pixel_cost``); 0 for the Gaussian loss."""
        if self.loss == "gaussian":
            return 0.0
        eps = self.outlier_fraction
        return eps / (1 - eps) * np.sqrt(2 * np.pi) * self.sigma / self.depth_range

    def inlier_weights(self, residual: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """Each pixel's weight times the posterior probability that it is an inlier of
        the robust loss's mixture, ``p = exp(-q) / (exp(-q) + kappa)`` with ``q = w r^2
        / 2`` (the E step of that mixture), and 0 where ``p < 1/2``.  A Gaussian
        likelihood with these weights has the robust one's gradient wherever the
        residuals are smooth, so its mode is the robust mode (a fixed point of
        iteratively reweighted least squares), and the foreground no person explains
        there (furniture, a body outside its model) weighs nothing instead of pulling
        people towards it.  ``p`` is 0 or 1 but within a few units of ``q`` of
        ``-log kappa``; the likelier outliers are left out altogether (weight 0, not
        ``w p``) because a pyramid level averages a coarse pixel's depth over its fine
        pixels of positive weight: with them kept there (weights ``w p``), the
        ensemble's MOTP through the command line was worse on 8 seeds of 8 (5 people,
        seeds 0-7: 1.15-3.12 cm against 1.12-2.83).  The Gaussian loss has no outliers:
        ``weight`` as it is.

        Parameters
        ----------
        residual : numpy.ndarray
            (P,) depth residuals, metres.
        weight : numpy.ndarray
            (P,) the pixels' weights.

        Returns
        -------
        numpy.ndarray
            (P,) the weights times the inlier probabilities.
        """
        weight = np.asarray(weight, float)
        if self.loss == "gaussian":
            return weight.copy()
        # beyond exp(700) the pixel is an outlier to double precision
        q = np.minimum(0.5 * weight * np.square(residual), 700.0)
        inlier = 1.0 / (1.0 + self.kappa() * np.exp(q))
        return np.where(inlier >= 0.5, weight * inlier, 0.0)

    def camera_noise(self, camera: int) -> tuple[float, float, float]:
        """``(a, b, margin)`` of camera index ``camera``: its sensor noise curve and
        foreground margin."""
        fit = self.sensor[camera] if self.sensor is not None and camera < len(self.sensor) \
            else None
        if fit is None:
            return 0.0, self.noise_z2, self.fg_threshold
        margin = self.fg_threshold if fit.fg_threshold is None else \
            max(self.fg_threshold, fit.fg_threshold)
        return fit.a, fit.b, margin

    def pixel_noise(self, pack: CameraPack) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flat per-pixel ``a``, ``b`` and foreground margin over the pack's cameras."""
        sizes = np.diff(pack.offsets)
        rows = np.array([self.camera_noise(i) for i in range(len(sizes))]).reshape(-1, 3)
        a, b, margin = (np.repeat(rows[:, k], sizes) for k in range(3))
        return a, b, margin

    def prepare(self, pack: CameraPack, depths: Sequence[np.ndarray | None],
                empty: np.ndarray, person_depth: np.ndarray | None = None) -> "Observation":
        """The flat arrays of one frame from raw per-camera depth (metres; ``None`` for
        a camera without a frame) and the empty-scene depth; ``person_depth``
        (:func:`person_entry_depth`) is where ``noise_depth="person"`` takes the
        likelihood's noise (the empty scene's depth where it is NaN or not given)."""
        raw = pack.flatten([None if d is None else np.asarray(d, dtype=np.float64)
                            for d in depths], fill=0.0)
        measured = np.isfinite(raw) & (raw > 0) & (raw < self.depth_range)
        a, b, margin = self.pixel_noise(pack)
        sd = a + b * empty ** 2
        foreground = measured & (raw < empty - margin - 3 * sd)
        obs = np.where(foreground, raw, empty)
        at = empty
        if self.noise_depth == "person" and person_depth is not None:
            at = np.where(np.isnan(person_depth), empty, person_depth)
        if self.noise_at_reading:
            at = np.where(foreground, raw, at)
        if at is not empty:
            sd = a + b * at ** 2
        if self.noise_depth == "none":
            sd = np.where(foreground, sd, 0.0) if self.noise_at_reading else 0.0
        noise = np.sqrt(self.sigma ** 2 + sd ** 2)
        weight = np.where(measured, self.tempering / noise ** 2, 0.0)
        present = np.array([d is not None for d in depths])
        return Observation(obs=obs, empty=empty, weight=weight, foreground=foreground,
                           raw=np.where(measured, raw, 0.0), cameras_present=present)


@dataclass
class Observation:
    """One frame, flattened over all cameras (see :class:`CameraPack`).

    Parameters
    ----------
    obs : numpy.ndarray
        Flat observed depth: the measurement at foreground pixels, the empty scene
        elsewhere.
    empty : numpy.ndarray
        Flat empty-scene depth.
    weight : numpy.ndarray
        Flat per-pixel likelihood weight (tempering over noise variance; 0 unmeasured).
    foreground : numpy.ndarray of bool
        Flat foreground mask.
    raw : numpy.ndarray
        Flat measured depth (0 where none).
    cameras_present : numpy.ndarray of bool
        Which cameras delivered a frame.
    """

    obs: np.ndarray
    empty: np.ndarray
    weight: np.ndarray
    foreground: np.ndarray
    raw: np.ndarray
    cameras_present: np.ndarray

    @property
    def n_foreground(self) -> int:
        return int(np.count_nonzero(self.foreground))
