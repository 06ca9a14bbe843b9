"""The depth sensor's noise, estimated from the recording itself (issue 13).

A stereo or structured-light camera's depth error grows with distance,
``sd(z) = a + b z^2`` (see :mod:`bayestrack.sim.noise`), with constants that depend
on the sensor, its baseline, the matcher and the scene; no default fits every
camera.  Most pixels of a recording see the static scene most of the time, so the
spread of each pixel's readings over time is the sensor's noise at that pixel's
depth; people walking through a pixel now and then are outliers a robust spread
ignores.

:func:`fit_sensor_noise`, per camera:

1. take up to ``max_frames`` frames spread over the recording and, per pixel with
   enough valid readings, the temporal median ``m`` and the median absolute
   deviation, ``s = 1.4826 MAD`` (the sd of a Gaussian with that MAD);
2. keep the *static* pixels, whose median agrees with the empty scene;
3. bin them by depth (equal-count bins), take the median ``s`` per bin and fit
   ``a + b z^2`` by non-negative least squares, weighted by the bins' sizes;
4. the foreground margin: the deficit ``empty - reading`` beyond ``3 sd(z)`` that
   the typical static pixel (the median over pixels) exceeds in at most ``fg_rate``
   of its frames, over the readings that are not part of a person
   (:func:`blob_readings`), so that what it measures are the sensor's own gross
   errors: stereo mismatches, flying pixels.

   A person is not rare at a static pixel: a pixel is static when its *median*
   reading is the empty scene, so people may cover it in up to half of the frames,
   and the ``1 - fg_rate`` quantile of a pixel's ``T`` readings is its largest one
   when ``T < 1 / fg_rate`` (60 frames or fewer).  One person passing over more than
   half of a camera's static pixels in the fitted frames then sets the margin to
   the height of a person's body: on a simulated recording (6 people entering and
   leaving, 30 frames) a camera got 0.78 m, where the sensor's own gives 0, and a
   1.05 m child standing within it was read as floor and never counted.  A person
   differs from a sensor error in being a surface: a patch of neighbouring pixels
   all well nearer than the empty scene, where a gross error of a stereo matcher
   or a flying pixel is a speck or a thin rim.  So the readings of every 3 x 3
   patch of a frame entirely more than ``static_tolerance`` beyond ``3 sd`` nearer
   than the empty scene, and those within one pixel of such a patch (the person's
   rim, where a depth edge throws flying pixels), are left out of the margin.  The
   margin then measures the sensor at a static pixel's other readings; independent
   errors fill a 3 x 3 patch with probability ``rate^9`` (1e-14 at 3 %), so a
   speckled sensor keeps its margin.

A ``noise: {a:, b:}`` entry of a camera in rig.yaml (:attr:`Camera.noise`) fixes a
and b instead.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import nnls

__all__ = ["SensorNoise", "blob_readings", "fit_noise_curve", "fit_sensor_noise",
           "recording_noise", "nanquantile_columns"]

#: Sub-pixel noise is invisible below the depth PNG's step: a uniform rounding error
#: of one step has sd step / sqrt(12), the least a reading can be trusted to.
_ROUNDING_SD = 1.0 / np.sqrt(12.0)


@dataclass(frozen=True)
class SensorNoise:
    """One camera's depth noise ``sd(z) = a + b z^2`` (metres) and the foreground
    margin ``fg_threshold`` (metres beyond ``3 sd``; ``None``: the observation
    model's own).

    Parameters
    ----------
    a : float
        Constant noise, metres.
    b : float
        Quadratic coefficient, 1/m.
    fg_threshold : float, optional
        Foreground margin, metres.
    """

    a: float
    b: float
    fg_threshold: float | None = None

    def sd(self, z: np.ndarray) -> np.ndarray:
        """Standard deviation of a reading at z-depth ``z``."""
        return self.a + self.b * np.asarray(z, dtype=np.float64) ** 2


def fit_noise_curve(depth: np.ndarray, spread: np.ndarray, bins: int = 16
                    ) -> tuple[float, float]:
    """Non-negative least-squares fit of ``spread ~ a + b depth^2``.

    Parameters
    ----------
    depth, spread : np.ndarray
        (n,) depths of static pixels and the robust sd of their readings.
    bins : int
        Equal-count depth bins whose median spreads are fitted (robust to the
        pixels a person stood on for much of the time).

    Returns
    -------
    (a, b) : tuple of float
    """
    depth = np.asarray(depth, float)
    spread = np.asarray(spread, float)
    if len(depth) < 2 * bins:
        raise ValueError("too few static pixels to fit the noise curve")
    edges = np.unique(np.quantile(depth, np.linspace(0, 1, bins + 1)))
    which = np.clip(np.searchsorted(edges, depth, side="right") - 1, 0, len(edges) - 2)
    zc, sc, w = [], [], []
    for k in range(len(edges) - 1):
        sel = which == k
        if sel.sum() >= 5:
            zc.append(np.median(depth[sel]))
            sc.append(np.median(spread[sel]))
            w.append(np.sqrt(sel.sum()))
    zc, sc, w = np.array(zc), np.array(sc), np.array(w)
    A = np.column_stack([np.ones_like(zc), zc ** 2]) * w[:, None]
    (a, b), _ = nnls(A, sc * w)
    return float(a), float(b)


def nanquantile_columns(x: np.ndarray, q: float) -> np.ndarray:
    """``np.nanquantile(x, q, axis=0)`` (its default linear method, to the last bit)
    in a few vectorised passes.

    numpy computes a NaN-aware quantile along an axis one column at a time in Python
    (``apply_along_axis``); over the tens of thousands of static pixels of a noise fit
    that took seconds per camera.  Here: one sort (NaNs last), each column's valid
    count ``k``, and numpy's interpolation between sorted values ``floor((k - 1) q)``
    and the next, with its two-sided form of the linear interpolation.

    Parameters
    ----------
    x : array_like, shape (T, P)
        The samples of each column; NaN where missing.
    q : float
        The quantile, in [0, 1].

    Returns
    -------
    numpy.ndarray, shape (P,)
        Each column's quantile of its non-NaN values; NaN for a column with none.
    """
    x = np.asarray(x)
    x = x if x.dtype in (np.float32, np.float64) else x.astype(np.float64)
    ordered = np.sort(x, axis=0)
    k = np.count_nonzero(~np.isnan(x), axis=0)
    virtual = (k - 1) * q
    last = np.maximum(k - 1, 0)
    below = np.minimum(np.floor(np.maximum(virtual, 0.0)).astype(np.intp), last)
    above = np.minimum(below + 1, last)
    a = np.take_along_axis(ordered, below[None], axis=0)[0]
    b = np.take_along_axis(ordered, above[None], axis=0)[0]
    t = virtual - below
    # numpy interpolates in the data's precision with weights rounded from doubles
    low, high = t.astype(x.dtype), (1 - t).astype(x.dtype)
    diff = b - a
    out = np.where(t >= 0.5, b - diff * high, a + diff * low)
    out[k == 0] = np.nan
    return out


def blob_readings(near: np.ndarray) -> np.ndarray:
    """The readings of a stack of frames that are part of a surface nearer than the
    empty scene (a person), not a sensor's isolated error (see the module notes).

    Parameters
    ----------
    near : np.ndarray
        (T, H, W) bool, readings well nearer than the empty scene.

    Returns
    -------
    np.ndarray
        (T, H, W) bool: the readings of ``near``'s 3 x 3 patches that are all near,
        grown by one pixel (the 8 neighbours) within each frame.
    """
    patch = np.ones((1, 3, 3), bool)  # within a frame, never across frames
    return ndimage.binary_dilation(ndimage.binary_opening(near, patch), patch)


def fit_sensor_noise(frames: np.ndarray, empty: np.ndarray, quantum: float = 0.001,
                     fg_rate: float = 0.01, min_valid: int = 5,
                     static_tolerance: float = 0.05,
                     fixed: tuple[float, float] | None = None) -> SensorNoise | None:
    """Fit one camera's noise from a stack of its frames.

    Parameters
    ----------
    frames : np.ndarray
        (T, H, W) depth readings in metres, 0 or non-finite where invalid.
    empty : np.ndarray
        (H, W) depth of the empty scene (0 where unknown).
    quantum : float
        The depth images' step (the camera's ``depth_scale``).
    fg_rate : float
        Rate of the sensor's gross errors the margin leaves to the foreground test on
        the typical static pixel, over its readings not part of a person (see the
        module notes).
    min_valid : int
        Least number of valid readings of a pixel to estimate its spread.
    static_tolerance : float
        How far (m, plus 3 sd) a pixel's temporal median may be from the empty scene
        for the pixel to count as static.
    fixed : (a, b), optional
        A known noise curve (rig.yaml); only the foreground margin is fitted.

    Returns
    -------
    SensorNoise or None
        ``None`` when too few frames or static pixels allow no fit.
    """
    S = np.asarray(frames, dtype=np.float64)
    if S.ndim != 3 or len(S) < min_valid:
        return None
    S = np.where(np.isfinite(S) & (S > 0), S, np.nan)
    with warnings.catch_warnings():  # pixels never measured are expected
        warnings.simplefilter("ignore", RuntimeWarning)
        n = np.isfinite(S).sum(axis=0)
        med = np.nanmedian(S, axis=0)
        mad = np.nanmedian(np.abs(S - med), axis=0)
    spread = np.maximum(1.4826 * mad, _ROUNDING_SD * quantum)
    bg = np.asarray(empty, dtype=np.float64)
    known = np.isfinite(bg) & (bg > 0)
    static = (n >= min_valid) & known & (np.abs(med - bg) < static_tolerance + 3 * spread)
    if static.sum() < 100:
        return None
    if fixed is not None:
        a, b = float(fixed[0]), float(fixed[1])
    else:
        try:
            a, b = fit_noise_curve(med[static], spread[static])
        except ValueError:
            return None
    sd = a + b * bg ** 2
    excess = (bg[None] - S) - 3 * sd[None]  # NaN where invalid or the scene unknown
    with np.errstate(invalid="ignore"):
        person = blob_readings(excess > static_tolerance)
    excess = np.where(person, np.nan, excess)[:, static]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # per pixel: the margin its readings exceed in a fraction fg_rate of frames
        margin = nanquantile_columns(excess, 1.0 - fg_rate)
    margin = margin[np.isfinite(margin)]
    fg = float(max(np.median(margin), 0.0)) if len(margin) else None
    return SensorNoise(a, b, fg)


def recording_noise(recording, backgrounds, max_frames: int = 60) -> list[SensorNoise | None]:
    """Each camera's :class:`SensorNoise`: fixed by rig.yaml's ``noise`` entry when the
    camera has one (the fitted foreground margin still applies), else fitted by
    :func:`fit_sensor_noise` from up to ``max_frames`` frames spread over the recording
    against ``backgrounds`` (per camera, as
    :func:`~bayestrack.background.recording_backgrounds` gives them).

    Parameters
    ----------
    recording : bayestrack.io.Recording
        The recording.
    backgrounds : sequence of numpy.ndarray or None
        Each camera's background depth.
    max_frames : int, optional
        Most frames read per camera.

    Returns
    -------
    list of SensorNoise or None
        Per camera, ``None`` when neither fixed nor fitted.
    """
    frames = recording.frames
    pick = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).astype(int))
    out = []
    for cam, bg in zip(recording.rig.cameras, backgrounds):
        stack = []
        if bg is not None:
            for k in pick:
                try:
                    stack.append(recording.depth(frames[k], cam.name))
                except ValueError:  # FrameError: a dropout, skip it
                    continue
        fixed = cam.noise
        fit = (fit_sensor_noise(np.array(stack), bg, cam.depth_scale, fixed=fixed)
               if stack else None)
        if fit is None and fixed is not None:
            fit = SensorNoise(float(fixed[0]), float(fixed[1]))
        out.append(fit)
    return out
