"""Sound interval evaluation of casadi SX functions, rounded outward.

:func:`interval_eval` runs the instruction list of a casadi SX ``Function``
(the one :mod:`dqverify.systems.codegen` compiles) on interval arguments, vectorised
over B boxes at once. Every operation returns an enclosure of the exact real
range of the operation over its operand intervals; each bound is then moved
outward by :data:`ULPS` units in the last place with ``numpy.nextafter``.
numpy's elementary functions are accurate to a few ulp (glibc's libm to at
most 2 ulp for sin/cos/tan/exp/log/atan), so moving both ends outward by 4 ulp
keeps the enclosure sound for the computed floating-point values.

Non-smooth or partial operations enclose conservatively: a division whose
denominator interval contains 0, ``tan`` over a pole, or ``log``/``sqrt`` of
an interval reaching below the domain give infinite or NaN-free widened
bounds (``-inf``/``inf``), never a too-small one.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .codegen import instructions
from ..errors import EnclosureError

__all__ = ["Interval", "interval_eval", "ULPS"]

ULPS = 4
_TWO_PI = 2.0 * math.pi


class Interval:
    """Arrays ``lo`` and ``hi`` of equal shape, lo <= hi elementwise."""

    __slots__ = ("lo", "hi")

    def __init__(self, lo, hi=None):
        lo = np.asarray(lo, dtype=np.float64)
        hi = lo if hi is None else np.asarray(hi, dtype=np.float64)
        self.lo, self.hi = np.broadcast_arrays(lo, hi)

    def __repr__(self):
        return f"Interval({self.lo!r}, {self.hi!r})"


def _out(lo, hi, ulps=ULPS):
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    lo = np.where(np.isnan(lo), -np.inf, lo)
    hi = np.where(np.isnan(hi), np.inf, hi)
    for _ in range(ulps):
        lo = np.nextafter(lo, -np.inf)
        hi = np.nextafter(hi, np.inf)
    return Interval(lo, hi)


def _exact(lo, hi):
    """Result that is exact (no rounding), e.g. negation, selection."""
    return Interval(lo, hi)


def _mul(a, b):
    with np.errstate(invalid="ignore"):
        p = np.stack([a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi])
    p = np.where(np.isnan(p), 0.0, p)  # 0 * inf: the real product over the box is 0
    return _out(p.min(axis=0), p.max(axis=0), 1)


def _div(a, b):
    zero_in = (b.lo <= 0.0) & (b.hi >= 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_lo = np.where(zero_in, -np.inf, 1.0 / b.hi)
        inv_hi = np.where(zero_in, np.inf, 1.0 / b.lo)
    inv = _out(inv_lo, inv_hi, 1)
    r = _mul(a, inv)
    lo = np.where(zero_in, -np.inf, r.lo)
    hi = np.where(zero_in, np.inf, r.hi)
    return Interval(lo, hi)


def _monotone(fun, a, increasing=True, ulps=ULPS):
    with np.errstate(all="ignore"):
        fl, fh = fun(a.lo), fun(a.hi)
    return _out(fl, fh, ulps) if increasing else _out(fh, fl, ulps)


def _sq(a):
    lo2, hi2 = a.lo * a.lo, a.hi * a.hi
    contains0 = (a.lo <= 0) & (a.hi >= 0)
    lo = np.where(contains0, 0.0, np.minimum(lo2, hi2))
    return _out(lo, np.maximum(lo2, hi2), 1)


def _trig(a, cos=False):
    """Enclosure of sin (or cos) over a: the end values, widened to ±1 where an extremum
    (sin: π/2 + 2kπ and −π/2 + 2kπ; cos: 2kπ and π + 2kπ) may lie inside."""
    lo, hi = a.lo, a.hi
    f = np.cos if cos else np.sin
    with np.errstate(invalid="ignore"):
        flo, fhi = f(lo), f(hi)
    rlo, rhi = np.minimum(flo, fhi), np.maximum(flo, fhi)
    pmax, pmin = (0.0, math.pi) if cos else (math.pi / 2, -math.pi / 2)
    tol = 1e-12 * (1 + np.abs(hi))  # err towards including an extremum (sound)
    kmax = np.ceil((lo - tol - pmax) / _TWO_PI)
    has_max = (pmax + kmax * _TWO_PI) <= hi + tol
    kmin = np.ceil((lo - tol - pmin) / _TWO_PI)
    has_min = (pmin + kmin * _TWO_PI) <= hi + tol
    wide = ~np.isfinite(lo) | ~np.isfinite(hi) | ((hi - lo) >= _TWO_PI)
    rhi = np.where(has_max | wide, 1.0, rhi)
    rlo = np.where(has_min | wide, -1.0, rlo)
    r = _out(rlo, rhi)
    return Interval(np.maximum(r.lo, -1.0), np.minimum(r.hi, 1.0))


def _tan(a):
    # poles at pi/2 + k pi
    k = np.ceil((a.lo - math.pi / 2) / math.pi)
    pole = (math.pi / 2 + k * math.pi) <= a.hi + 1e-12 * (1 + np.abs(a.hi))
    wide = ~np.isfinite(a.lo) | ~np.isfinite(a.hi) | ((a.hi - a.lo) >= math.pi)
    r = _monotone(np.tan, a)
    bad = pole | wide
    return Interval(np.where(bad, -np.inf, r.lo), np.where(bad, np.inf, r.hi))


def _sqrt(a):
    r = _monotone(lambda v: np.sqrt(np.maximum(v, 0.0)), a)
    return Interval(np.maximum(r.lo, 0.0), np.where(a.hi < 0, np.inf, r.hi))


def _log(a):
    r = _monotone(lambda v: np.log(np.maximum(v, 0.0)), a)
    return Interval(np.where(a.lo <= 0, -np.inf, r.lo), np.where(a.hi <= 0, np.inf, r.hi))


def _abs(a):
    contains0 = (a.lo <= 0) & (a.hi >= 0)
    lo = np.where(contains0, 0.0, np.minimum(np.abs(a.lo), np.abs(a.hi)))
    return _exact(lo, np.maximum(np.abs(a.lo), np.abs(a.hi)))


def _powc(a, c):
    """a ** c for a constant c (interval c degenerate)."""
    c = float(c)
    if c == 0:
        return _exact(np.ones_like(a.lo), np.ones_like(a.hi))
    if c.is_integer():
        ci = int(c)
        if ci == 2:
            return _sq(a)
        if ci > 0:
            if ci % 2 == 1:
                return _monotone(lambda v: np.power(v, ci), a)
            b = _abs(a)
            return _monotone(lambda v: np.power(v, ci), b)
        # negative integer: 1 / a^|c|
        return _div(_exact(np.ones_like(a.lo), np.ones_like(a.hi)), _powc(a, -c))
    # non-integer exponent: defined for a >= 0
    b = Interval(np.maximum(a.lo, 0.0), np.maximum(a.hi, 0.0))
    with np.errstate(all="ignore"):
        if c > 0:
            r = _monotone(lambda v: np.power(v, c), b)
        else:
            r = _monotone(lambda v: np.power(v, c), b, increasing=False)
    lo = np.where(a.lo < 0, np.minimum(r.lo, 0.0) if c > 0 else -np.inf, r.lo)
    return Interval(lo, np.where(a.lo < 0, np.inf, r.hi) if c < 0 else r.hi)


def _pow(a, b):
    if np.all(b.lo == b.hi) and np.all(b.lo == b.lo.flat[0]):
        return _powc(a, b.lo.flat[0])
    # general: exp(b * log(a)) for a > 0
    return _monotone(np.exp, _mul(b, _log(a)))


def _cmp(op, a, b):
    if op == ca.OP_LT:
        t, f = a.hi < b.lo, a.lo >= b.hi
    elif op == ca.OP_LE:
        t, f = a.hi <= b.lo, a.lo > b.hi
    elif op == ca.OP_EQ:
        t = (a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo)
        f = (a.hi < b.lo) | (b.hi < a.lo)
    else:  # NE
        f = (a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo)
        t = (a.hi < b.lo) | (b.hi < a.lo)
    lo = np.where(t, 1.0, 0.0)
    hi = np.where(f, 0.0, 1.0)
    return _exact(lo, hi)


def _truth(a):
    """(definitely true, definitely false) of an interval used as a boolean."""
    f = (a.lo == 0) & (a.hi == 0)
    t = (a.lo > 0) | (a.hi < 0)
    return t, f


def _if_else_zero(c, x):
    t, f = _truth(c)
    lo = np.where(t, x.lo, np.where(f, 0.0, np.minimum(x.lo, 0.0)))
    hi = np.where(t, x.hi, np.where(f, 0.0, np.maximum(x.hi, 0.0)))
    return _exact(lo, hi)


def _atan2(y, x):
    # conservative: exact where x > 0 strictly (monotone pieces), else [-pi, pi]
    pos = x.lo > 0
    with np.errstate(all="ignore"):
        c = np.stack([np.arctan2(y.lo, x.lo), np.arctan2(y.lo, x.hi),
                      np.arctan2(y.hi, x.lo), np.arctan2(y.hi, x.hi)])
    r = _out(c.min(axis=0), c.max(axis=0))
    return Interval(np.where(pos, r.lo, -math.pi - 1e-15), np.where(pos, r.hi, math.pi + 1e-15))


def _unary(op, a):
    if op == ca.OP_ASSIGN:
        return a
    if op == ca.OP_NEG:
        return _exact(-a.hi, -a.lo)
    if op == ca.OP_EXP:
        return _monotone(np.exp, a)
    if op == ca.OP_LOG:
        return _log(a)
    if op == ca.OP_SQRT:
        return _sqrt(a)
    if op == ca.OP_SQ:
        return _sq(a)
    if op == ca.OP_TWICE:
        return _exact(2.0 * a.lo, 2.0 * a.hi)
    if op == ca.OP_SIN:
        return _trig(a)
    if op == ca.OP_COS:
        return _trig(a, cos=True)
    if op == ca.OP_TAN:
        return _tan(a)
    if op == ca.OP_ATAN:
        return _monotone(np.arctan, a)
    if op == ca.OP_ASIN:
        return _monotone(lambda v: np.arcsin(np.clip(v, -1, 1)), a)
    if op == ca.OP_ACOS:
        return _monotone(lambda v: np.arccos(np.clip(v, -1, 1)), a, increasing=False)
    if op == ca.OP_FABS:
        return _abs(a)
    if op == ca.OP_INV:
        return _div(_exact(np.ones_like(a.lo), np.ones_like(a.hi)), a)
    if op == ca.OP_TANH:
        return _monotone(np.tanh, a)
    if op == ca.OP_SINH:
        return _monotone(np.sinh, a)
    if op == ca.OP_COSH:
        b = _abs(a)
        return _monotone(np.cosh, b)
    if op == ca.OP_ASINH:
        return _monotone(np.arcsinh, a)
    if op == ca.OP_ERF:
        from math import erf
        verf = np.vectorize(erf, otypes=[float])
        return _monotone(verf, a)
    if op == ca.OP_FLOOR:
        return _exact(np.floor(a.lo), np.floor(a.hi))
    if op == ca.OP_CEIL:
        return _exact(np.ceil(a.lo), np.ceil(a.hi))
    if op == ca.OP_SIGN:
        return _exact(np.sign(a.lo), np.sign(a.hi))
    if op == ca.OP_NOT:
        t, f = _truth(a)
        return _exact(np.where(f, 1.0, 0.0), np.where(t, 0.0, 1.0))
    if op == ca.OP_EXPM1:
        return _monotone(np.expm1, a)
    if op == ca.OP_LOG1P:
        return _monotone(lambda v: np.log1p(np.maximum(v, -1.0)), a)
    raise EnclosureError(f"no interval enclosure for casadi operation {op}")


def _binary(op, a, b):
    if op == ca.OP_ADD:
        return _out(a.lo + b.lo, a.hi + b.hi, 1)
    if op == ca.OP_SUB:
        return _out(a.lo - b.hi, a.hi - b.lo, 1)
    if op == ca.OP_MUL:
        return _mul(a, b)
    if op == ca.OP_DIV:
        return _div(a, b)
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        return _pow(a, b)
    if op in (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE):
        return _cmp(op, a, b)
    if op == ca.OP_AND:
        ta, fa = _truth(a)
        tb, fb = _truth(b)
        return _exact(np.where(ta & tb, 1.0, 0.0), np.where(fa | fb, 0.0, 1.0))
    if op == ca.OP_OR:
        ta, fa = _truth(a)
        tb, fb = _truth(b)
        return _exact(np.where(ta | tb, 1.0, 0.0), np.where(fa & fb, 0.0, 1.0))
    if op == ca.OP_IF_ELSE_ZERO:
        return _if_else_zero(a, b)
    if op == ca.OP_FMIN:
        return _exact(np.minimum(a.lo, b.lo), np.minimum(a.hi, b.hi))
    if op == ca.OP_FMAX:
        return _exact(np.maximum(a.lo, b.lo), np.maximum(a.hi, b.hi))
    if op == ca.OP_ATAN2:
        return _atan2(a, b)
    if op == ca.OP_HYPOT:
        return _sqrt(_binary(ca.OP_ADD, _sq(a), _sq(b)))
    if op == ca.OP_COPYSIGN:
        m = _abs(a)
        pos, neg = b.lo >= 0, b.hi < 0
        lo = np.where(pos, m.lo, np.where(neg, -m.hi, -m.hi))
        hi = np.where(pos, m.hi, np.where(neg, -m.lo, m.hi))
        return _exact(lo, hi)
    raise EnclosureError(f"no interval enclosure for casadi operation {op}")


_PARTIAL_UNARY = {
    ca.OP_SQRT: lambda a: a.lo < 0,
    ca.OP_LOG: lambda a: a.lo <= 0,
    ca.OP_LOG1P: lambda a: a.lo <= -1,
    ca.OP_ASIN: lambda a: (a.lo < -1) | (a.hi > 1),
    ca.OP_ACOS: lambda a: (a.lo < -1) | (a.hi > 1),
}


def _partial(op, a, b=None):
    """Where an operation may leave its domain on the operand intervals (its value at some
    point of the box is NaN) although the enclosure returned is finite."""
    if b is None:
        test = _PARTIAL_UNARY.get(op)
        return None if test is None else test(a)
    if op in (ca.OP_POW, ca.OP_CONSTPOW):
        const = np.all(b.lo == b.hi) and np.all(b.lo == b.lo.flat[0])
        if const and float(b.lo.flat[0]).is_integer():
            return None  # integer powers are total (a zero base of a negative one: inf bounds)
        return a.lo < 0 if const and float(b.lo.flat[0]) > 0 else a.lo <= 0
    return None


def interval_eval(fn: ca.Function, args: list, *, track_undefined: bool = False):
    """Evaluate an SX Function on interval arguments.

    Parameters
    ----------
    fn : casadi.Function
        An SX function with dense vector inputs.
    args : list[tuple[ndarray, ndarray]]
        For input i, ``(lo, hi)`` arrays of shape (B, n_i): B boxes at once.
    track_undefined : bool
        Also return, per output, a (B, n_out_i) boolean array that is True where the value
        may be undefined or infinite at some point of the box: an operation left its domain
        (sqrt, log, log1p, asin, acos, a fractional power of a negative number) or an
        intermediate enclosure is unbounded. The enclosure alone treats such operations
        conservatively on their domain only; a decision about a comparison (a set's
        ``where``) must not trust it there, since NaN compares false.

    Returns
    -------
    list[Interval]
        For output i, an :class:`Interval` with arrays of shape (B, n_out_i),
        enclosing the range of the output over each box; with ``track_undefined``, the pair
        (intervals, undefined flags).
    """
    B = None
    ins = []
    for i, (lo, hi) in enumerate(args):
        lo = np.atleast_2d(np.asarray(lo, float))
        hi = np.atleast_2d(np.asarray(hi, float))
        if np.any(lo > hi):
            raise EnclosureError(f"input {i}: lower bound above upper bound")
        B = lo.shape[0] if B is None else max(B, lo.shape[0])
        ins.append((lo, hi))
    w = {}
    bad = {}
    outs = []
    flags = []
    for i in range(fn.n_out()):
        k = fn.sparsity_out(i).numel()
        outs.append([np.zeros((B, k)), np.zeros((B, k))])
        flags.append(np.zeros((B, k), dtype=bool))
    for op, o, i, c in instructions(fn):
        if op == ca.OP_INPUT:
            sp = fn.sparsity_in(i[0])
            elem = sp.row()[i[1]] + sp.get_col()[i[1]] * sp.size1()
            lo, hi = ins[i[0]]
            w[o[0]] = Interval(np.broadcast_to(lo[:, elem], (B,)), np.broadcast_to(hi[:, elem], (B,)))
            used = ()
        elif op == ca.OP_OUTPUT:
            sp = fn.sparsity_out(o[0])
            elem = sp.row()[o[1]] + sp.get_col()[o[1]] * sp.size1()
            outs[o[0]][0][:, elem] = w[i[0]].lo
            outs[o[0]][1][:, elem] = w[i[0]].hi
            if track_undefined:
                flags[o[0]][:, elem] = bad[i[0]]
            continue
        elif op == ca.OP_CONST:
            w[o[0]] = Interval(np.full(B, c))
            used = ()
        else:
            used = (i[0],) if (len(i) == 1 or op == ca.OP_ASSIGN) else (i[0], i[1])
            operands = [w[k] for k in used]  # read before the result may reuse their slot
            if track_undefined:  # the operands' flags and domains, before the slot is reused
                flag = np.zeros(B, dtype=bool)
                for k in used:
                    flag = flag | bad[k]
                p = _partial(op, *operands)
                if p is not None:
                    flag = flag | p
            w[o[0]] = _unary(op, operands[0]) if len(used) == 1 else _binary(op, *operands)
        if track_undefined:
            r = w[o[0]]
            bad[o[0]] = np.broadcast_to(~(np.isfinite(r.lo) & np.isfinite(r.hi))
                                        | (flag if used else False), (B,))
    res = [Interval(lo, hi) for lo, hi in outs]
    return (res, flags) if track_undefined else res
