"""The birth proposal's grid kernels, one definition for both of its users.

:class:`~bayestrack.inference.rjmcmc.DataDrivenProposal` and
:class:`~bayestrack.inference.rjmcmc.UnexplainedBirth` draw and price births and
relocations in Python with these; the chain kernel
(:func:`~bayestrack.inference.rjmcmc_kernels.chain_steps`) prices the reverse birth of
the deaths it draws with the same functions on the same arrays, so the two paths give
a death the same ratio to the bit (``tests/test_rjmcmc_fastpaths.py``).  Plain arrays
in, deterministic, GIL-free (STYLE item 6).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["mixture_log_density", "cell_points", "fixed_point", "given_point",
           "unexplained_cdf", "logaddexp", "given_log_density"]


@njit(cache=True, nogil=True)
def mixture_log_density(xy, log_cells, xmin, ymin, cell, peaks, log_peak, peak_sd, sides, a,
                        log_z, log_prior_weight):
    """:meth:`~bayestrack.inference.rjmcmc.DataDrivenProposal.log_density` in one pass
    (called for every birth, death and relocation, where numpy's per-call overhead was
    ~50 us): the log-sum of the occupancy cell's density (``log_cells``, weight
    included), the Gaussian bumps at ``peaks`` (``log_peak``: log of the weight of one
    bump) and the box prior.

    Parameters
    ----------
    xy : numpy.ndarray
        (k, 2) ground points.
    log_cells : numpy.ndarray
        (ny, nx) log density of the occupancy part per cell, its weight included.
    xmin, ymin, cell : float
        The grid's corner and cell size, metres.
    peaks : numpy.ndarray
        (p, 2) the bumps' centres.
    log_peak, peak_sd : float
        Log weight of one bump, and the bumps' spread.
    sides : numpy.ndarray
        (2, 2) the area's sides (x, then y).
    a, log_z, log_prior_weight : float
        The box prior's tail precision, log normaliser and log weight.

    Returns
    -------
    numpy.ndarray
        (k,) log densities.
    """
    ny, nx = log_cells.shape
    out = np.empty(xy.shape[0])
    terms = np.empty(peaks.shape[0] + 2)
    log_norm = -math.log(2.0 * math.pi * peak_sd * peak_sd)
    for k in range(xy.shape[0]):
        e = 0.0
        for d in range(2):
            o = max(sides[d, 0] - xy[k, d], 0.0) + max(xy[k, d] - sides[d, 1], 0.0)
            e += o * o
        terms[0] = log_prior_weight - a * e - log_z
        ix = math.floor((xy[k, 0] - xmin) / cell)
        iy = math.floor((xy[k, 1] - ymin) / cell)
        terms[1] = -np.inf
        if 0 <= ix < nx and 0 <= iy < ny:
            terms[1] = log_cells[int(iy), int(ix)]
        for q in range(peaks.shape[0]):
            dx = xy[k, 0] - peaks[q, 0]
            dy = xy[k, 1] - peaks[q, 1]
            terms[2 + q] = log_peak + log_norm - 0.5 * (dx * dx + dy * dy) / (peak_sd * peak_sd)
        hi = terms.max()
        if hi == -np.inf:
            out[k] = hi
            continue
        total = 0.0
        for t in terms:
            total += math.exp(t - hi)
        out[k] = hi + math.log(total)
    return out


@njit(cache=True, nogil=True)
def cell_points(u, cdf, xmin, ymin, cell, nx):
    """Points drawn from a grid density: per row of uniforms ``u`` (n, 3), the cell
    whose CDF interval holds ``u[:, 0]``, then uniform within it.

    Parameters
    ----------
    u : numpy.ndarray
        (n, 3) uniforms.
    cdf : numpy.ndarray
        (ny * nx,) the cells' cumulative distribution, row-major.
    xmin, ymin, cell : float
        The grid's corner and cell size, metres.
    nx : int
        Cells per row.

    Returns
    -------
    numpy.ndarray
        (n, 2) points.
    """
    out = np.empty((u.shape[0], 2))
    for k in range(u.shape[0]):
        _cell_point(u[k, 0], u[k, 1], u[k, 2], cdf, xmin, ymin, cell, nx, out[k])
    return out


@njit(cache=True, inline="always")
def _cell_point(u_cell, u_x, u_y, cdf, xmin, ymin, cell, nx, out):
    """:func:`cell_points` of one row of uniforms, into ``out`` (2,)."""
    idx = min(np.searchsorted(cdf, u_cell, side="right"), cdf.shape[0] - 1)
    iy, ix = divmod(idx, nx)
    out[0] = xmin + (ix + u_x) * cell
    out[1] = ymin + (iy + u_y) * cell


@njit(cache=True, nogil=True)
def fixed_point(u, z, cdf, xmin, ymin, cell, nx, prior_weight, peak_weight, peaks, peak_sd,
                sides, a, out):
    """One point of :class:`~bayestrack.inference.rjmcmc.DataDrivenProposal` into
    ``out`` (2,), from the uniforms ``u[:4]`` (the part, then the part's own) and the
    normals ``z[:2]``: with probability ``prior_weight`` the box prior (per side,
    uniform inside or a half-normal tail of precision ``2 a`` outside, in proportion
    to their masses), with ``peak_weight`` a bump of ``peak_sd`` at one of ``peaks``
    chosen uniformly, else a cell of the occupancy's ``cdf`` and uniform within it.
    Python's births and the chain kernel's draw with this one function.

    Parameters
    ----------
    u : numpy.ndarray
        (>= 4,) uniforms.
    z : numpy.ndarray
        (>= 2,) standard normals.
    cdf : numpy.ndarray
        (ny * nx,) the occupancy's cumulative distribution over cells.
    xmin, ymin, cell : float
        The grid's corner and cell size, metres.
    nx : int
        Cells per row.
    prior_weight, peak_weight : float
        The prior's and the peaks' shares.
    peaks : numpy.ndarray
        (p, 2) the bumps' centres.
    peak_sd : float
        Their spread.
    sides : numpy.ndarray
        (2, 2) the area's sides.
    a : float
        The box prior's tail precision.
    out : numpy.ndarray
        (2,) receives the point.
    """
    if u[0] < prior_weight:
        half = math.sqrt(math.pi / a) / 2
        for d in range(2):
            lo, hi = sides[d, 0], sides[d, 1]
            w = hi - lo
            v = u[1 + d] * (w + 2 * half)
            s = abs(z[d]) / math.sqrt(2 * a)
            out[d] = lo + v if v < w else (lo - s if v < w + half else hi + s)
    elif u[0] < prior_weight + peak_weight:
        i = min(int(u[1] * peaks.shape[0]), peaks.shape[0] - 1)
        out[0] = peaks[i, 0] + peak_sd * z[0]
        out[1] = peaks[i, 1] + peak_sd * z[1]
    else:
        _cell_point(u[1], u[2], u[3], cdf, xmin, ymin, cell, nx, out)


@njit(cache=True, nogil=True)
def given_point(u, z, unit_cdf, weight, xmin, ymin, cell, nx, cdf, prior_weight, peak_weight,
                peaks, peak_sd, sides, a, out):
    """One point of :class:`~bayestrack.inference.rjmcmc.UnexplainedBirth` given some
    people into ``out`` (2,), from the uniforms ``u[:8]`` and normals ``z[:2]``: with
    probability ``weight`` (``u[4]``) a cell of the unexplained evidence's
    ``unit_cdf`` (:func:`unexplained_cdf` over its total) and uniform within it
    (``u[5:8]``), else :func:`fixed_point` (``u[:4]``, ``z``; the arguments from
    ``cdf`` on).  Python's births and the chain kernel's draw with this one function.

    Parameters
    ----------
    u : numpy.ndarray
        (>= 8,) uniforms.
    z : numpy.ndarray
        (>= 2,) standard normals.
    unit_cdf : numpy.ndarray
        (ny * nx,) the unexplained evidence's cumulative distribution (unused when
        ``weight`` is 0).
    weight : float
        The unexplained part's weight.
    xmin, ymin, cell : float
        The grid's corner and cell size, metres.
    nx : int
        Cells per row.
    cdf, prior_weight, peak_weight, peaks, peak_sd, sides, a
        :func:`fixed_point`'s arguments.
    out : numpy.ndarray
        (2,) receives the point.
    """
    if weight > 0 and u[4] < weight:
        _cell_point(u[5], u[6], u[7], unit_cdf, xmin, ymin, cell, nx, out)
    else:
        fixed_point(u, z, cdf, xmin, ymin, cell, nx, prior_weight, peak_weight, peaks,
                    peak_sd, sides, a, out)


@njit(cache=True, nogil=True)
def unexplained_cdf(counts, xmin, ymin, cell, people, radius, out):
    """Into ``out`` (ny * nx,) the cumulative sum of ``counts`` over the cells whose
    centre is at least ``radius`` from every row of ``people`` (n, 2); returns the
    total (0 when everything is explained).

    Each person marks the cells around it (the same distance test on the same centres
    as a test of every cell against every person, so the same cells and the same
    sums), then one pass sums: 3-4 us on a 60 x 40 grid with 10 people instead of the
    ~26 us of the all-pairs pass, which the chain kernel pays on every death it draws.

    Parameters
    ----------
    counts : numpy.ndarray
        (ny, nx) non-negative cell weights.
    xmin, ymin, cell : float
        The grid's corner and cell size, metres.
    people : numpy.ndarray
        (n, 2) ground positions.
    radius : float
        The explained radius, metres.
    out : numpy.ndarray
        (ny * nx,) receives the cumulative sums.

    Returns
    -------
    float
        The total.
    """
    ny, nx = counts.shape
    r2 = radius * radius
    explained = np.zeros(ny * nx, dtype=np.bool_)
    reach = int(math.ceil(radius / cell)) + 1
    for k in range(people.shape[0]):
        px, py = people[k, 0], people[k, 1]
        if not (math.isfinite(px) and math.isfinite(py)):
            continue  # never closer than radius to a cell centre
        # the cell whose centre is nearest, clipped so that far points stay integers
        jx = int(min(max(math.floor((px - xmin) / cell), -reach - 1.0), nx + reach + 1.0))
        jy = int(min(max(math.floor((py - ymin) / cell), -reach - 1.0), ny + reach + 1.0))
        for iy in range(max(jy - reach, 0), min(jy + reach + 1, ny)):
            cy = ymin + (iy + 0.5) * cell
            for ix in range(max(jx - reach, 0), min(jx + reach + 1, nx)):
                cx = xmin + (ix + 0.5) * cell
                dx = cx - px
                dy = cy - py
                if dx * dx + dy * dy < r2:
                    explained[iy * nx + ix] = True
    total = 0.0
    for iy in range(ny):
        for ix in range(nx):
            c = counts[iy, ix]
            if c > 0.0 and explained[iy * nx + ix]:
                c = 0.0
            total += c
            out[iy * nx + ix] = total
    return total


@njit(cache=True)
def logaddexp(x, y):
    """``np.logaddexp`` of two floats, the same operations as numpy's (so the same
    bits).

    Parameters
    ----------
    x, y : float
        Log values.

    Returns
    -------
    float
        ``log(exp(x) + exp(y))``.
    """
    if x == y:
        return x + math.log(2.0)
    t = x - y
    if t > 0:
        return x + math.log1p(math.exp(-t))
    if t <= 0:
        return y + math.log1p(math.exp(t))
    return t


@njit(cache=True, nogil=True)
def given_log_density(xy, cdf, total, weight, log_keep, log_cell_area, nx, ny, xmin, ymin,
                      cell, log_cells, fxmin, fymin, fcell, peaks, log_peak, peak_sd, sides, a,
                      log_z, log_prior_weight):
    """:meth:`~bayestrack.inference.rjmcmc.UnexplainedBirth` given some people, at the
    points ``xy`` (k, 2): the log of ``(1 - w) q_fixed(xy) + w mass(cell) / (total
    cell_area)``, ``w`` = ``weight`` (0: the fixed mixture alone, ``log_keep`` =
    ``log(1 - w)``), ``q_fixed`` :func:`mixture_log_density` (the arguments from
    ``log_cells`` on) and ``mass(cell)`` the unexplained evidence of the cell of
    ``xy`` from the people's :func:`unexplained_cdf` ``cdf`` of total ``total`` (0
    outside the grid of ``nx`` x ``ny`` cells at ``xmin``, ``ymin``).

    Parameters
    ----------
    xy : numpy.ndarray
        (k, 2) ground points.
    cdf : numpy.ndarray
        (ny * nx,) :func:`unexplained_cdf` given the people.
    total : float
        Its total.
    weight, log_keep, log_cell_area : float
        The unexplained part's weight, ``log(1 - weight)`` and the log of a cell's area.
    nx, ny : int
        The grid's cells per row and rows.
    xmin, ymin, cell : float
        The grid's corner and cell size.
    log_cells, fxmin, fymin, fcell, peaks, log_peak, peak_sd, sides, a, log_z, log_prior_weight
        :func:`mixture_log_density`'s arguments.

    Returns
    -------
    numpy.ndarray
        (k,) log densities.
    """
    out = mixture_log_density(xy, log_cells, fxmin, fymin, fcell, peaks, log_peak, peak_sd,
                              sides, a, log_z, log_prior_weight)
    if weight == 0.0:
        return out
    for k in range(xy.shape[0]):
        ix = math.floor((xy[k, 0] - xmin) / cell)
        iy = math.floor((xy[k, 1] - ymin) / cell)
        part = -np.inf
        if 0 <= ix < nx and 0 <= iy < ny:
            flat = int(iy) * nx + int(ix)
            mass = cdf[flat] - (cdf[flat - 1] if flat > 0 else 0.0)
            v = weight * mass / total
            if v > 0.0:
                part = math.log(v) - log_cell_area
        out[k] = logaddexp(log_keep + out[k], part)
    return out
