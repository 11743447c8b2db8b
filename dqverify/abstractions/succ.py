"""Successor enumeration shared by the kernels, for both model representations.

A uniform abstraction stores each pair's successors as a box of cell coordinates
(``lo``/``hi``, wrapped in periodic dimensions); an explicit model stores CSR rows
(``succ_off``/``succ``). These small numba functions give the t-th successor of a pair in
either form, so that a kernel written once serves both (``explicit`` selects the form; the
arrays of the other form are dummies).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .explicit import ExplicitModel

__all__ = ["box_size", "box_cell", "pair_count", "pair_succ", "model_arrays", "fill_succ",
           "max_successors", "cursor_cell", "cursor_advance"]


@njit(cache=True, inline="always")
def box_size(lo, hi, p):
    tot = 1
    for k in range(lo.shape[1]):
        tot *= hi[p, k] - lo[p, k] + 1
    return tot


@njit(cache=True, inline="always")
def box_cell(lo, hi, strides, npts, p, t):
    """Flat id of the t-th cell of pair p's box (coordinates taken modulo npts)."""
    rem = t
    c = 0
    for k in range(lo.shape[1]):
        w = hi[p, k] - lo[p, k] + 1
        c += ((lo[p, k] + rem % w) % npts[k]) * strides[k]
        rem //= w
    return c


@njit(cache=True, inline="always")
def pair_count(lo, hi, succ_off, explicit, p):
    """Number of successors of pair p (0: the input is not enabled)."""
    if explicit:
        return succ_off[p + 1] - succ_off[p]
    if lo[p, 0] < 0:
        return 0
    return box_size(lo, hi, p)


@njit(cache=True, inline="always")
def pair_succ(lo, hi, strides, npts, succ_off, succ, explicit, p, t):
    """The t-th successor of pair p."""
    if explicit:
        return succ[succ_off[p] + t]
    return box_cell(lo, hi, strides, npts, p, t)


def model_arrays(model):
    """(lo, hi, strides, npts, succ_off, succ, explicit) for either representation."""
    if isinstance(model, ExplicitModel):
        z2 = np.zeros((1, 1), np.int16)
        z1 = np.ones(1, np.int64)
        return z2, z2, z1, z1, model.succ_off, model.succ, True
    g = model.grid
    return (model.lo, model.hi, g.strides, g.npts, np.zeros(1, np.int64),
            np.zeros(1, np.int32), False)


@njit(cache=True, inline="always")
def cursor_cell(cur, strides, npts):
    """Flat id of the cell at the box cursor ``cur`` (a coordinate past ``npts`` wrapped
    once: boxes are never wider than a periodic dimension)."""
    c = 0
    for k in range(len(cur)):
        v = cur[k]
        if v >= npts[k]:
            v -= npts[k]
        c += v * strides[k]
    return c


@njit(cache=True, inline="always")
def cursor_advance(cur, lo, hi):
    """Move the cursor to the box's next cell, first coordinate fastest (an odometer with no
    division per cell); False after the last one."""
    for k in range(len(cur)):
        cur[k] += 1
        if cur[k] <= hi[k]:
            return True
        cur[k] = lo[k]
    return False


@njit(cache=True, inline="always")
def fill_succ(lo, hi, strides, npts, succ_off, succ, explicit, p, buf, cur):
    """Write the successors of pair p into ``buf`` and return their count (0: disabled).

    Boxes are walked as an odometer over their coordinates (first dimension fastest, a
    coordinate past ``npts`` wrapped once: boxes are never wider than a periodic dimension),
    with no division per cell; ``cur`` is scratch of length n.
    """
    if explicit:
        a = succ_off[p]
        m = succ_off[p + 1] - a
        for t in range(m):
            buf[t] = succ[a + t]
        return m
    if lo[p, 0] < 0:
        return 0
    lp, hp = lo[p], hi[p]
    tot = 1
    for k in range(len(lp)):
        tot *= hp[k] - lp[k] + 1
        cur[k] = lp[k]
    for t in range(tot):
        buf[t] = cursor_cell(cur, strides, npts)
        cursor_advance(cur, lp, hp)
    return tot


def max_successors(model, index=None) -> int:
    """A buffer size for :func:`fill_succ`: at least the successor count of every enabled pair
    (CSR: the longest row; boxes: the product of the widest extent per dimension, from the
    predecessor ``index`` when one is at hand, else over the enabled pairs — a disabled pair
    sets only its first lower coordinate)."""
    lo, hi, _, _, succ_off, _, explicit = model_arrays(model)
    if explicit:
        return max(int(np.diff(succ_off).max(initial=0)), 1)
    if index is not None:
        return max(int(np.prod(index.maxw)), 1)
    return max(int(np.prod(_max_widths(lo, hi))), 1)


@njit(cache=True)
def _max_widths(lo, hi):
    """The widest extent per dimension over the enabled pairs (1 where none is), in one pass
    and without the temporaries of a numpy expression (8 bytes per coordinate and pair)."""
    n = lo.shape[1]
    w = np.ones(n, np.int64)
    for p in range(lo.shape[0]):
        if lo[p, 0] < 0:
            continue
        for k in range(n):
            x = hi[p, k] - lo[p, k] + 1
            if x > w[k]:
                w[k] = x
    return w
