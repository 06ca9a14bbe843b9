"""The person model: a vertical cylinder (the body) under a sphere (the head).

Each person's height ``h`` (top of the head above the ground) is part of the state
(issue 19); :func:`shapes_for_heights` is the one place a height becomes a body, and
:func:`height_slopes` its derivative, which the Jacobian kernels take.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["PersonShape", "shape_array", "shapes_for_heights", "height_slopes", "HEAD_SCALING",
           "GIRTH_SCALING"]

#: The share of a height change the head radius follows, relative to the base shape's
#: proportions (0: a fixed head, 1: the head scales like the height).  Children's heads
#: are relatively larger, so the head changes much less than the height.
HEAD_SCALING = 0.4

#: The share of a height change the body radius follows, in the same sense, when a
#: shape's ``girth_scaling`` asks for it.  Shoulder breadth is about the same fraction
#: of stature in children and adults (about 0.23: some 0.26 m at 1.15 m, 0.40 m at
#: 1.75 m), so girth could scale with height: a 1.1 m child's body would have a
#: radius of 0.13 m, not 0.2 m.  At most 1, so the radius stays positive for any
#: positive height.  Not the default (``PersonShape.girth_scaling = 0``): measured on
#: the real recordings, narrower short people let rjmcmc explain an arm or stereo
#: noise as a second person (oak-topview exact count 12/13 -> 10/13, pcl-five-people
#: seed 2 counts 6), while pf's children gained (median height error 0.093 -> 0.034 m
#: on seed 1).
GIRTH_SCALING = 1.0


@dataclass(frozen=True)
class PersonShape:
    """A person standing at (x, y): a vertical cylinder of radius ``body_radius`` from
    z = 0 to z = ``body_height`` (closed by its top disc) and a sphere of radius
    ``head_radius`` centred at z = ``body_height + head_radius``.  Metres.

    Parameters
    ----------
    body_radius, body_height, head_radius : float, optional
        The cylinder's radius and height and the head's radius, metres.
    girth_scaling : float, optional
        The share of a relative height change the body radius follows, in [0, 1]
        (:data:`GIRTH_SCALING` is the anthropometric one; 0 keeps every body's radius).
    girth_shorter_only : bool, optional
        Whether the body radius follows only heights below :attr:`height` (people
        taller than the base keep ``body_radius``): narrower children without making
        tall people wider than the radius the adult model was measured with.
    """

    body_radius: float = 0.2
    body_height: float = 1.5
    head_radius: float = 0.12
    girth_scaling: float = 0.0
    girth_shorter_only: bool = False

    def __post_init__(self):
        for name in ("body_radius", "body_height", "head_radius"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"PersonShape.{name} must be positive, got {value!r}")
        if not 0.0 <= self.girth_scaling <= 1.0:
            raise ValueError("PersonShape.girth_scaling must be in [0, 1], got "
                             f"{self.girth_scaling!r}")

    @property
    def height(self) -> float:
        """Top of the head above the ground."""
        return self.body_height + 2 * self.head_radius

    def for_heights(self, heights) -> np.ndarray:
        """(n, 3) shape rows of people of the given heights (see
        :func:`shapes_for_heights`)."""
        return shapes_for_heights(self, heights)

    def as_array(self, n: int) -> np.ndarray:
        """(n, 3) rows ``[body_radius, body_height, head_radius]``: the per-person form
        the render kernels take (so people of different sizes render the same way)."""
        return np.tile(np.array([self.body_radius, self.body_height, self.head_radius],
                                dtype=np.float64), (n, 1))


def shape_array(shape: "PersonShape | np.ndarray", n: int) -> np.ndarray:
    """Per-person shape rows for ``n`` people from one shape or an (n, 3) array.

    Parameters
    ----------
    shape : PersonShape or array_like, shape (n, 3)
        One shape or per-person rows.
    n : int
        Number of people.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        The rows.

    Raises
    ------
    ValueError
        If an array has the wrong shape.
    """
    if isinstance(shape, PersonShape):
        return shape.as_array(n)
    arr = np.ascontiguousarray(shape, dtype=np.float64)
    if arr.shape != (n, 3):
        raise ValueError(f"expected per-person shapes of shape ({n}, 3), got {arr.shape}")
    return arr


def shapes_for_heights(base: PersonShape, heights) -> np.ndarray:
    """(n, 3) rows ``[body_radius, body_height, head_radius]`` of people of ``heights``
    (n,) metres, shaped like ``base``: the body radius follows a ``base.girth_scaling``
    share and the head radius a :data:`HEAD_SCALING` share of the relative height
    change ``h / base.height - 1`` (children are narrower), and the body is the rest,
    ``body_height = h - 2 head_radius``.

    Linear in ``h``, so the derivatives (:func:`height_slopes`) are constants; a
    height of ``base.height`` gives ``base`` exactly.

    Parameters
    ----------
    base : PersonShape
        The shape scaled.
    heights : array_like, shape (n,)
        Heights, metres.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        The rows.
    """
    h = np.ascontiguousarray(heights, dtype=np.float64).reshape(-1)
    out = np.empty((len(h), 3))
    shape_rows(h, base.body_radius, base.body_height, base.head_radius, base.height,
               base.girth_scaling, base.girth_shorter_only, HEAD_SCALING, out)
    return out


@njit(cache=True, nogil=True)
def shape_rows(h, body_radius, body_height, head_radius, height, girth, shorter_only,
               head_scaling, out):
    """Into ``out`` (k, 3), the shape rows of heights ``h`` (k,) of the body family
    given by its numbers (:func:`shapes_for_heights`, for kernels)."""
    # jitted: samplers ask for one or two rows per proposal, where even plain Python
    # floats cost ~10 us a call
    for k in range(h.shape[0]):
        rel = h[k] / height - 1.0
        rh = head_radius * (1.0 + head_scaling * rel)
        out[k, 0] = body_radius * (1.0 + girth * (min(rel, 0.0) if shorter_only else rel))
        # the base height gives the base body exactly, not up to rounding, so callers
        # that pass no heights render as they did with one fixed shape
        out[k, 1] = body_height if h[k] == height else h[k] - 2.0 * rh
        out[k, 2] = rh


def height_slopes(base: PersonShape) -> tuple[float, float, float]:
    """``(d body_height / dh, d head_radius / dh, d body_radius / dh)`` of
    :func:`shapes_for_heights`.

    Parameters
    ----------
    base : PersonShape
        The shape scaled.

    Returns
    -------
    tuple of float
        The three derivatives.

    Raises
    ------
    ValueError
        For a ``girth_shorter_only`` shape with girth scaling, whose body radius is
        not linear in the height (no constant slope).
    """
    if base.girth_shorter_only and base.girth_scaling:
        raise ValueError("height_slopes: a girth_shorter_only shape has no constant "
                         "body-radius slope")
    drh = base.head_radius * HEAD_SCALING / base.height
    return 1.0 - 2.0 * drh, drh, base.body_radius * base.girth_scaling / base.height
