"""A controller as self-contained C99 for embedded targets: ``NAME.h`` and ``NAME.c``.

The source holds the grid (first point, spacing, points, periodic flags), the input values and
the packed tables (winning bits, input choices, next memories, initial memories; for automaton
controllers the transition table, the start cells, the cells' letter classes and the sets'
tests) or the decision trees of a compressed controller, as ``static const`` arrays, and four
functions — no allocation, no I/O, only ``<math.h>``:

``void NAME_reset(NAME_state *s)``
    forget the memory (a run starts at the next step);
``void NAME_set_fallback(NAME_fallback fn, void *ctx)``
    the hook ``NAME_step`` calls before it returns ``NAME_OUTSIDE``, ``NAME_LOSING`` or
    ``NAME_OFF_MODEL`` (it may write a fallback input, e.g. a safe stop; NULL: none);
``int NAME_cell(const double x[NAME_N], long *cell)``
    the cell of a state, computed with the same floating-point operations as
    :meth:`dqverify.abstractions.grid.UniformGrid.locate` (and ``wrap`` for periodic
    coordinates, numpy's ``mod``), so both agree bit for bit;
``int NAME_step(NAME_state *s, const double x[NAME_N], double u[NAME_NU])``
    the input to apply: ``NAME_OK`` (u written), ``NAME_DONE`` (a reach goal is reached, no
    input), ``NAME_OUTSIDE`` (x outside the grid), ``NAME_LOSING`` (x not in the winning
    domain of the current memory) or, with the runtime monitor, ``NAME_OFF_MODEL`` (x not in
    the successor box predicted at the previous step); the same semantics as
    :meth:`Controller.step` and :class:`dqverify.games.monitor.RuntimeMonitor`.

The runtime monitor (:func:`write_monitor_c`) is ``NAME_monitor.c``, compiled apart. The
winning bits are packed 8 to a byte, choices, memories and tree nodes in the narrowest integer
type that holds them.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..errors import DQVerifyError
from ..games.monitor import TOLERANCE_CELLS
from ..systems.codegen import c_function_source
from .files import write_atomic

__all__ = ["write_c", "write_tree_c", "write_monitor_c", "object_bytes"]

_NAME = re.compile(r"^[A-Za-z_][A-Za-z_0-9]{0,30}$")


def _ctype(values, signed=True) -> str:
    lo, hi = (int(values.min()), int(values.max())) if values.size else (0, 0)
    for bits in (8, 16, 32):
        if signed and -(1 << (bits - 1)) <= lo and hi < (1 << (bits - 1)):
            return f"int{bits}_t"
        if not signed and lo >= 0 and hi < (1 << bits):
            return f"uint{bits}_t"
    return "int64_t"


def _array(ctype, name, values, per_line=16) -> str:
    flat = np.asarray(values).ravel()
    if ctype == "double":
        items = [repr(float(v)) if np.isfinite(v) else "0.0" for v in flat]
    else:
        items = [str(int(v)) for v in flat]
    if not items:
        items = ["0"]
    lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    return f"static const {ctype} {name}[{max(1, len(flat))}] = {{\n  " + ",\n  ".join(lines) + "\n};\n"


def _check_name(name):
    if not _NAME.match(name):
        raise DQVerifyError(f"the C name must be an identifier of at most 31 characters, got "
                            f"{name!r}")


def _grid_of(ctrl):
    g = ctrl.grid
    if g is None or not hasattr(g, "first"):
        raise DQVerifyError("C export needs a controller on a uniform grid (a dynamic model's "
                            "states live in its regions' lattices)")
    return g


def _grid_arrays(g, npts_type="int64_t") -> list:
    return [_array("double", "first", g.first), _array("double", "eta", g.eta),
            _array(npts_type, "npts", g.npts), _array("int64_t", "strides", g.strides),
            _array("uint8_t", "periodic", np.asarray(g.periodic_mask, np.uint8))]


def write_c(ctrl, folder, name: str = "dqv", monitor=None) -> list:
    """Write ``folder/name.h`` and ``folder/name.c`` for the uniform controller ``ctrl``
    (memory tables, or an automaton controller with the sets its letters are read from), and
    with ``monitor`` (a :class:`~dqverify.games.monitor.SuccessorModel`) the runtime monitor
    in ``name_monitor.h``/``name_monitor.c`` (:func:`write_monitor_c`).

    A dynamic model's controller goes to :func:`_write_dynamic_c` (its regions and the
    choosing rule; no monitor). Returns the paths. Raises :class:`DQVerifyError` for automaton
    sets the C runtime cannot decide, a monitor on a dynamic model, or a name that is not a C
    identifier.
    """
    _check_name(name)
    if ctrl.grid is None and getattr(ctrl, "chain", None) is not None:
        if monitor is not None:
            raise DQVerifyError("the runtime monitor needs a uniform grid (a dynamic model's "
                                "states live in its regions' lattices)")
        return _write_dynamic_c(ctrl, Path(folder), name)
    g = _grid_of(ctrl)
    folder = Path(folder)
    K, N = ctrl.winning.shape
    P = name.upper()
    win = np.packbits(ctrl.winning, axis=1, bitorder="little")  # K × ceil(N/8)
    if ctrl.automaton is not None:
        tables, letter = _automaton_parts(ctrl, P)
        choose = letter + _AUTOMATON_CHOOSE
    else:
        tables = _memory_tables(ctrl)
        choose = _MEMORY_CHOOSE
    src = [f"""/* {name}.c: generated by dqverify (see {name}.h). */
#include <math.h>
#include <stdint.h>
#include "{name}.h"
{_monitor_include(name, monitor)}
#define NCELLS {N}L
#define NMEM {K}
#define NBYTES {win.shape[1]}
""", *_grid_arrays(g), _array("double", "inputs", ctrl.inputs),
           _array("uint8_t", "winning", win), _array(_ctype(ctrl.choice), "choice", ctrl.choice),
           *tables, f"""
{_IS_WINNING}
{_PY_MOD}
{_coords_text(P)}
{_cell_text(name, P)}""", choose.replace("NAME", name).replace("PFX", P),
           _step_text(name, P, monitor is not None)]
    return _write(folder, name, _header_text(ctrl, name, P, K, N, g.n, ctrl.inputs.shape[1],
                                             monitor is not None), "".join(src), ctrl, monitor)


def _write_dynamic_c(ctrl, folder, name) -> list:
    """A dynamic model's controller: the regions S_i (their boxes, ω-contractions, lattices,
    next and previous regions) and the choosing rule of
    :meth:`dqverify.abstractions.dynamic.DynamicModel.track` in C, the tables over the global
    state ids, as :meth:`Controller.step` on a dynamic model (the region is committed before
    the memory's test for memory tables, after it for automata, as there)."""
    ch = ctrl.chain
    R = len(ch.regions)
    n = len(ch.regions[0].lo)
    nu = ctrl.inputs.shape[1]
    K, N = ctrl.winning.shape
    P = name.upper()
    if any(not hasattr(lat, "first") for lat in ch.lattices):
        raise DQVerifyError("C export of a dynamic model needs uniform lattices in its regions")
    lo = np.array([r.lo for r in ch.regions], float)
    hi = np.array([r.hi for r in ch.regions], float)
    clo = np.array([r.contraction(ch.omega)[0] for r in ch.regions], float)
    chi = np.array([r.contraction(ch.omega)[1] for r in ch.regions], float)
    wrap = np.array([r.wrap for r in ch.regions], np.int64)
    h = -1 if ch.heading_dim is None else int(ch.heading_dim)
    centre_h = (lo[:, h] + hi[:, h]) / 2.0 if h >= 0 else np.zeros(R)
    prev = np.full(R, -1) if ch.prev_region is None else np.asarray(ch.prev_region)
    lat = ch.lattices
    win = np.packbits(ctrl.winning, axis=1, bitorder="little")
    if ctrl.automaton is not None:
        if h >= 0:
            hl = -ch.period / 2 if ctrl.heading_lower is None else float(ctrl.heading_lower)
            wrap_text = (f"  double xw[PFX_N];\n  for (int i = 0; i < PFX_N; ++i) xw[i] = x[i];\n"
                         f"  xw[{h}] = {hl!r} + py_mod(x[{h}] - ({hl!r}), PERIOD);\n")
        else:
            wrap_text = "  const double *xw = x;\n"
        tables, letter = _automaton_parts(ctrl, P, wrap_text)
        choose = letter + _AUTOMATON_CHOOSE
        commit_before, commit_after = "", "\n  s->region = r;"
    else:
        tables = _memory_tables(ctrl)
        choose = _MEMORY_CHOOSE
        commit_before, commit_after = "\n  s->region = r;", ""
    src = [f"""/* {name}.c: generated by dqverify (see {name}.h): a dynamic model's controller, its
 * regions and their lattices, and the choosing rule. */
#include <math.h>
#include <stdint.h>
#include "{name}.h"

#define NCELLS {N}L
#define NMEM {K}
#define NBYTES {win.shape[1]}
#define NREG {R}
#define HDIM {h}
#define PERIOD {float(ch.period)!r}
""", _array("double", "r_lo", lo), _array("double", "r_hi", hi),
           _array("double", "r_clo", clo), _array("double", "r_chi", chi),
           _array("int8_t", "r_wrap", wrap), _array("double", "r_centre_h", centre_h),
           _array(_ctype(ch.next_region), "next_region", ch.next_region),
           _array(_ctype(prev), "prev_region", prev),
           _array("int64_t", "offsets", np.asarray(ch.offsets)[:R]),
           _array("double", "l_first", np.array([g.first for g in lat])),
           _array("double", "l_eta", np.array([g.eta for g in lat])),
           _array("int64_t", "l_npts", np.array([g.npts for g in lat])),
           _array("int64_t", "l_strides", np.array([g.strides for g in lat])),
           _array("uint8_t", "l_periodic", np.array([g.periodic_mask for g in lat], np.uint8)),
           _array("double", "inputs", ctrl.inputs), _array("uint8_t", "winning", win),
           _array(_ctype(ctrl.choice), "choice", ctrl.choice), *tables, f"""
{_IS_WINNING}
{_PY_MOD}{_AXIS_CELL}
/* x with its heading shifted by a multiple of the period towards region r */
static void align(const double x[{P}_N], int r, double xa[{P}_N]) {{
  for (int k = 0; k < {P}_N; ++k) xa[k] = x[k];
  if (HDIM >= 0) xa[HDIM] += PERIOD * nearbyint((r_centre_h[r] - x[HDIM]) / PERIOD);
}}

/* xa in the box lo..hi of region r (its wrap coordinate free) */
static int in_box(const double xa[{P}_N], int r, const double *lo, const double *hi) {{
  for (int k = 0; k < {P}_N; ++k) {{
    if (k == r_wrap[r]) continue;
    if (!(xa[k] >= lo[r * {P}_N + k] && xa[k] <= hi[r * {P}_N + k])) return 0;
  }}
  return 1;
}}

static int in_region(const double x[{P}_N], int r, int contracted) {{
  double xa[{P}_N];
  align(x, r, xa);
  return contracted ? in_box(xa, r, r_clo, r_chi) : in_box(xa, r, r_lo, r_hi);
}}

/* the choosing rule: stay while x is in S_r^omega, else the next region if x lies in it,
 * else back to the previous one */
static int track(const double x[{P}_N], int r) {{
  if (in_region(x, r, 1)) return r;
  int nx = (int)next_region[r];
  if (in_region(x, nx, 0) || prev_region[r] < 0) return nx;
  int pv = (int)prev_region[r];
  return in_region(x, pv, 0) ? pv : nx;
}}

/* the global state id of x in region r (SCOTS's rule on its lattice), -1 outside */
static long locate(const double x[{P}_N], int r) {{
  double xa[{P}_N];
  align(x, r, xa);
  if (!in_box(xa, r, r_lo, r_hi)) return -1;
  long id = 0;
  for (int k = 0; k < {P}_N; ++k) {{
    const int i = r * {P}_N + k;
    long ck = axis_cell(xa[k], l_first[i], l_eta[i], (long)l_npts[i], l_periodic[i]);
    if (ck < 0) return -1;
    id += ck * (long)l_strides[i];
  }}
  return (long)offsets[r] + id;
}}

int {name}_cell(const double x[{P}_N], long *cell) {{
  long c = locate(x, 0);
  if (c < 0) return {P}_OUTSIDE;
  *cell = c;
  return {P}_OK;
}}
""", choose.replace("NAME", name).replace("PFX", P), _fallback_text(name), f"""
void {name}_reset({name}_state *s) {{
  s->memory = -1;
  s->region = -1;
}}

static int fail(const double x[{P}_N], double u[{P}_NU], int status) {{
  if (fallback_fn) fallback_fn(x, u, status, fallback_ctx);
  return status;
}}

int {name}_step({name}_state *s, const double x[{P}_N], double u[{P}_NU]) {{
  for (int k = 0; k < {P}_N; ++k)
    if (!isfinite(x[k])) return fail(x, u, {P}_OUTSIDE);
  int r = s->region < 0 ? 0 : track(x, s->region);
  long cell = locate(x, r);
  if (cell < 0) return fail(x, u, {P}_OUTSIDE);{commit_before}
  long j = choose(s, x, (const long *)0, cell);
  if (j == -2) return fail(x, u, {P}_LOSING);{commit_after}
  if (j < 0) return {P}_DONE;
  for (int k = 0; k < {P}_NU; ++k) u[k] = inputs[j * {P}_NU + k];
  return {P}_OK;
}}
"""]
    header = _header_text(ctrl, name, P, K, N, n, nu, False).replace(
        "  int memory;       /* -1: a run starts at the next step */\n",
        "  int memory;       /* -1: a run starts at the next step */\n"
        "  int region;       /* the region S_i the choosing rule tracks (-1: S_0 next) */\n")
    return _write(folder, name, header, "".join(src), ctrl, None)


#: the winning bit of (memory, cell) in the packed table
_IS_WINNING = """static int is_winning(int m, long c) {
  return (winning[(long)m * NBYTES + (c >> 3)] >> (c & 7)) & 1;
}
"""


def _memory_tables(ctrl) -> list:
    """The initial memories and the next-memory table of a memory controller."""
    return [_array("uint8_t", "initial", np.asarray(ctrl.initial, np.uint8)),
            _array(_ctype(ctrl.next_memory), "next_memory", ctrl.next_memory)]


def _write(folder, name, header, source, ctrl, monitor) -> list:
    folder.mkdir(parents=True, exist_ok=True)
    h, c = folder / f"{name}.h", folder / f"{name}.c"
    write_atomic(h, header)
    write_atomic(c, source)
    out = [h, c]
    if monitor is not None:
        out += write_monitor_c(monitor, folder, name)
    return out


def _monitor_include(name, monitor) -> str:
    return "" if monitor is None else f'#include "{name}_monitor.h"\n'


#: the table runtime's choice: the memory's winning bit, its input and next memory
_MEMORY_CHOOSE = """
/* the input index at the cell (>= 0), -1: a reach goal is reached, -2: losing */
static long choose(NAME_state *s, const double x[PFX_N], const long c[PFX_N], long cell) {
  (void)x;
  (void)c;
  int m = s->memory;
  if (m < 0) {
    for (m = 0; m < NMEM; ++m)
      if (initial[m] && is_winning(m, cell)) break;
    if (m == NMEM) return -2;
  } else if (!is_winning(m, cell)) {
    return -2;
  }
  long j = (long)choice[(long)m * NCELLS + cell];
  s->memory = (int)next_memory[(long)m * NCELLS + cell];
  return j < 0 ? -1 : j;
}
"""


#: the automaton table runtime's choice: the winning bit and the input of (q, cell)
_AUTOMATON_CHOOSE = """
/* the input index (>= 0), -1: every continuation is accepted, -2: losing; the memory is the
 * automaton's state after the measured state's letter */
static long choose(NAME_state *s, const double x[PFX_N], const long c[PFX_N], long cell) {
  (void)c;
  int q = automaton_state(s, x, cell);
  if (q < 0 || !is_winning(q, cell)) return -2;
  s->memory = q;
  long j = (long)choice[(long)q * NCELLS + cell];
  return j < 0 ? -1 : j;
}
"""

#: the automaton tree runtime's choice: the tree of the state the letter leads to
_AUTOMATON_TREE_CHOOSE = """
/* the tree of the automaton's state after the letter: an input index (>= 0), -1: every
 * continuation is accepted, -2: losing */
static long choose(NAME_state *s, const double x[PFX_N], const long c[PFX_N], long cell) {
  int q = automaton_state(s, x, cell);
  if (q < 0) return -2;
  long l = walk((long)roots[q], c);
  if (l == -3) return -2;
  s->memory = q;
  return l < 0 ? -1 : l;
}
"""


#: the state brought into the sets' range before their tests: periodic axes of the grid
_GRID_WRAP = """  double xw[PFX_N];
  for (int i = 0; i < PFX_N; ++i) {
    xw[i] = x[i];
    if (periodic[i]) {
      double lo = first[i] - eta[i] / 2.0;
      xw[i] = lo + py_mod(x[i] - lo, (double)npts[i] * eta[i]);
    }
  }
"""


def _automaton_parts(ctrl, P, wrap: str = _GRID_WRAP) -> tuple:
    """(the tables and set tests, ``letter_of``) of an automaton controller, C text: the
    letter from the cell's class where it is certain, else from the sets' boxes and ``where``
    constraints at the (wrapped) state, as :meth:`Controller.letter_of`; then
    ``automaton_state``: q ← δ(q, letter(x)) from the memory (the initial state where a run
    starts, if its cell is in the start domain)."""
    dpa = ctrl.automaton
    must = np.asarray(ctrl.class_must, np.int64)
    may = np.asarray(ctrl.class_may, np.int64)
    need = 0
    for a, b in zip(must, may):
        if a != b:
            need |= int(b) & ~int(a)
    sets = ctrl.sets or {}
    n = ctrl.grid.n if ctrl.grid is not None else len(ctrl.chain.regions[0].lo)
    tests, funcs = [], []
    for b, atom in enumerate(dpa.atoms):
        if not (need >> b) & 1:
            tests.append(f"static int in_set_{b}(const double x[{P}_N]) {{ (void)x; return 0; }}\n")
            continue
        s = sets.get(atom)
        if s is None or not hasattr(s, "boxes") or not hasattr(s, "where"):
            raise DQVerifyError(f"C export: the letter of atom {atom!r} cannot be decided in C "
                                "(its set is not stored with this controller, or it is an "
                                "input atom): export from the spec (dqverify export SPEC "
                                "--controller-c DIR)")
        lo = np.array([bx.lo for bx in s.boxes], np.float64).reshape(-1, n)
        hi = np.array([bx.hi for bx in s.boxes], np.float64).reshape(-1, n)
        lines = [f"static int in_set_{b}(const double x[{P}_N]) {{",
                 f"  /* {atom}: {len(lo)} box(es)"
                 + (f", where {'; '.join(c.text for c in s.where)}" if s.where else "") + " */",
                 "  int in = 0;"]
        for i in range(len(lo)):
            cond = " && ".join(f"x[{k}] >= {_cdouble(lo[i, k])} && x[{k}] <= {_cdouble(hi[i, k])}"
                               for k in range(n)) or "1"
            lines.append(f"  if ({cond}) in = 1;")
        for w, c in enumerate(s.where):
            fname = f"where_{b}_{w}"
            funcs.append(c_function_source(c.fn, fname))
            lines.append(f"  if (in) {{ double v; {fname}(x, &v); in = v >= 1.0; }}")
        lines.append("  return in;\n}\n")
        tests.append("\n".join(lines))
    calls = "\n".join(f"    if (((must >> {b}) & 1) || (((may >> {b}) & 1) && in_set_{b}(xw))) "
                      f"s |= 1L << {b};" for b in range(len(dpa.atoms)))
    start = np.packbits(np.asarray(ctrl.start_winning, bool), bitorder="little")
    tables = [_array("uint8_t", "start_winning", start),
              _array(_ctype(dpa.delta), "delta", dpa.delta),
              _array(_ctype(ctrl.cell_class), "cell_class", ctrl.cell_class),
              _array("int64_t", "class_must", must), _array("int64_t", "class_may", may),
              *funcs, *tests]
    letter = f"""
#define NLETTERS {dpa.n_letters}L
#define Q0 {int(dpa.initial)}

/* the letter of the measured state: bit k set iff x lies in the set of atom k (certain cells
 * from their class, boundary cells from the sets at the wrapped state) */
static long letter_of(const double x[PFX_N], long cell) {{
  long k = (long)cell_class[cell];
  long must = (long)class_must[k], may = (long)class_may[k];
  if (must == may) return must;
{wrap}  long s = 0;
{calls}
  return s;
}}

/* the automaton's state after the measured state's letter, -1: a run cannot start here */
static int automaton_state(const NAME_state *s, const double x[PFX_N], long cell) {{
  int prev = s->memory;
  if (prev < 0) {{
    if (!((start_winning[cell >> 3] >> (cell & 7)) & 1)) return -1;
    prev = Q0;
  }}
  return (int)delta[(long)prev * NLETTERS + letter_of(x, cell)];
}}
"""
    return tables, letter


def _cdouble(v) -> str:
    v = float(v)
    return "INFINITY" if v == np.inf else "(-INFINITY)" if v == -np.inf else repr(v)


def _header_text(ctrl, name, P, K, N, n, nu, monitor=False) -> str:
    """``name.h``: the constants, the state and the functions of the runtime."""
    kind = "automaton: memory = the parity automaton's state" if ctrl.automaton is not None \
        else ctrl.kind
    mon = f"""  int armed;        /* the monitor holds the previous step's successor box */
  long lo[{P}_N], hi[{P}_N]; /* its integer cell coordinates (hi may wrap, periodic axes) */
""" if monitor else ""
    return f"""/* {name}.h: a dqverify controller ({kind}, {K} memory value(s), {N} cells,
 * {len(ctrl.inputs)} inputs). Generated by dqverify; self-contained C99, no allocation. */
#ifndef {P}_H
#define {P}_H

#define {P}_N {n}      /* state dimension */
#define {P}_NU {nu}     /* input dimension */
#define {P}_MONITOR {1 if monitor else 0} /* 1: {name}_step checks the successor boxes */
#define {P}_OK 0       /* u written */
#define {P}_DONE 1     /* reach goal reached: no input needed */
#define {P}_OUTSIDE (-1) /* state outside the grid (or not finite) */
#define {P}_LOSING (-2)  /* state outside the winning domain of the current memory */
#define {P}_OFF_MODEL (-3) /* state outside the successor box predicted at the previous step */

typedef struct {{
  int memory;       /* -1: a run starts at the next step */
{mon}}} {name}_state;

/* called by {name}_step before it returns OUTSIDE, LOSING or OFF_MODEL: it may write a
 * fallback input into u (e.g. a safe stop); ctx is the pointer given to {name}_set_fallback */
typedef void (*{name}_fallback)(const double x[{P}_N], double u[{P}_NU], int status,
                                void *ctx);

void {name}_reset({name}_state *s);
void {name}_set_fallback({name}_fallback fn, void *ctx); /* NULL: none (the default) */
int {name}_cell(const double x[{P}_N], long *cell);
int {name}_step({name}_state *s, const double x[{P}_N], double u[{P}_NU]);

#endif
"""


#: numpy's float mod in C, shared by both runtimes (the periodic axes' wrap)
_PY_MOD = """/* numpy's float mod (npy_divmod): the result has the sign of the divisor */
static double py_mod(double a, double b) {
  double r = fmod(a, b);
  if (r != 0.0) {
    if ((b < 0) != (r < 0)) r += b;
  } else {
    r = copysign(0.0, b);
  }
  return r;
}
"""

#: SCOTS's cell rule on one axis (numpy's float mod on a periodic one, as UniformGrid.locate:
#: wrapped values always have a cell), shared by the uniform runtimes' ``coords`` and the
#: dynamic runtime's ``locate``, so that every runtime locates states alike
_AXIS_CELL = """
/* the cell index of xk on an axis (first point, spacing, points, periodic), -1 outside */
static long axis_cell(double xk, double first_k, double eta_k, long npts_k, int periodic_k) {
  if (periodic_k) {
    double lo = first_k - eta_k / 2.0;
    xk = lo + py_mod(xk - lo, (double)npts_k * eta_k);
  }
  double d = xk - first_k;
  double h = eta_k / 2.0;
  double ck = floor((d + h) / eta_k);
  if (periodic_k) {
    if (!(ck >= 0)) return -1;
    if (ck > (double)(npts_k - 1)) ck = (double)(npts_k - 1);
  } else {
    if (!(d > -h && d < (double)npts_k * eta_k + h)) return -1;
    if (ck < 0 || ck >= (double)npts_k) return -1;
  }
  return (long)ck;
}
"""


def _coords_text(P) -> str:
    """``coords``: a state's integer cell coordinates by :data:`_AXIS_CELL` (after it), shared
    by the table and tree runtimes."""
    return _AXIS_CELL + f"""
static int coords(const double x[{P}_N], long c[{P}_N]) {{
  for (int k = 0; k < {P}_N; ++k) {{
    if (!isfinite(x[k])) return {P}_OUTSIDE;
    c[k] = axis_cell(x[k], first[k], eta[k], (long)npts[k], periodic[k]);
    if (c[k] < 0) return {P}_OUTSIDE;
  }}
  return {P}_OK;
}}
"""


def _cell_text(name, P) -> str:
    """``NAME_cell``: the cell id from the coordinates and the strides."""
    return f"""int {name}_cell(const double x[{P}_N], long *cell) {{
  long c[{P}_N];
  long id = 0;
  if (coords(x, c) != {P}_OK) return {P}_OUTSIDE;
  for (int k = 0; k < {P}_N; ++k) id += c[k] * (long)strides[k];
  *cell = id;
  return {P}_OK;
}}
"""


def _fallback_text(name) -> str:
    """The fallback hook: a static pointer (zero-initialised: none) and its setter."""
    return f"""
static {name}_fallback fallback_fn; /* zero-initialised: no fallback */
static void *fallback_ctx;

void {name}_set_fallback({name}_fallback fn, void *ctx) {{
  fallback_fn = fn;
  fallback_ctx = ctx;
}}
"""


def _step_text(name, P, monitor) -> str:
    """reset, the fallback hook and ``NAME_step`` around a runtime's ``choose`` (the table's,
    the automaton's or the tree's), with the monitor's two calls where it is exported."""
    arm0 = "\n  s->armed = 0;" if monitor else ""
    check = (f"\n  if (s->armed && !{name}_in_box(c, s->lo, s->hi)) "
             f"return fail(s, x, u, {P}_OFF_MODEL);") if monitor else ""
    done = "{ s->armed = 0; return " + P + "_DONE; }" if monitor else f"return {P}_DONE;"
    predict = f"\n  {name}_predict(c, j, s->lo, s->hi);\n  s->armed = 1;" if monitor else ""
    return _fallback_text(name) + f"""
void {name}_reset({name}_state *s) {{
  s->memory = -1;{arm0}
}}

static int fail({name}_state *s, const double x[{P}_N], double u[{P}_NU], int status) {{
  (void)s;{arm0}
  if (fallback_fn) fallback_fn(x, u, status, fallback_ctx);
  return status;
}}

int {name}_step({name}_state *s, const double x[{P}_N], double u[{P}_NU]) {{
  long c[{P}_N];
  if (coords(x, c) != {P}_OK) return fail(s, x, u, {P}_OUTSIDE);{check}
  long cell = 0;
  for (int k = 0; k < {P}_N; ++k) cell += c[k] * (long)strides[k];
  long j = choose(s, x, c, cell);
  if (j == -2) return fail(s, x, u, {P}_LOSING);
  if (j < 0) {done}
  for (int k = 0; k < {P}_NU; ++k) u[k] = inputs[j * {P}_NU + k];{predict}
  return {P}_OK;
}}
"""


def write_tree_c(ctrl, trees, folder, name: str = "dqv", monitor=None, stride: int = 1) -> list:
    """``folder/name.h`` and ``folder/name.c`` for a compressed controller
    (:func:`dqverify.api.compress`): the same functions as :func:`write_c`, with the lookup
    tables replaced by one decision tree per memory value (or automaton state) over the cells'
    integer coordinates, whose leaves hold a label — input ℓ // ``stride`` with next memory
    ℓ % ``stride`` (stride 1: the memory is not the tree's to say) — DONE (−2, a reach goal)
    or LOSING (−3, outside that memory's winning domain). The nodes are in preorder (a node's
    left child follows it), each a coordinate, a threshold and the index of its right child,
    in ``const`` tables of the narrowest types, the trees one after the other from their
    ``roots``; no floating-point division after the cell's coordinates. An automaton
    controller keeps its letter tables and reads the tree of the state the letter leads to.
    ``trees``: a sequence of :class:`~dqverify.games.compress.DecisionTree` (one tree: a
    memoryless controller). With ``monitor``, the runtime monitor beside it
    (:func:`write_monitor_c`). Returns the paths."""
    _check_name(name)
    g = _grid_of(ctrl)
    if hasattr(trees, "feature"):
        trees = [trees]
    K, N = ctrl.winning.shape
    if len(trees) != K:
        raise DQVerifyError(f"{len(trees)} trees for a controller with {K} memory values")
    folder = Path(folder)
    n, nu = g.n, ctrl.inputs.shape[1]
    P = name.upper()
    roots = np.cumsum([0] + [t.n_nodes for t in trees])[:-1]
    feature = np.concatenate([t.feature for t in trees])
    threshold = np.concatenate([t.threshold for t in trees])
    right = np.concatenate([np.where(t.feature >= 0, t.right + r, -1)
                            for t, r in zip(trees, roots)])
    label = np.concatenate([t.label for t in trees])
    header = _header_text(ctrl, name, P, K, N, n, nu, monitor is not None).replace(
        "Generated by dqverify;", "Compressed into decision trees by dqverify;")
    tables = [_array(_ctype(feature), "feature", feature),
              _array(_ctype(threshold), "threshold", threshold),
              _array(_ctype(right), "right", right), _array(_ctype(label), "label", label),
              _array(_ctype(roots), "roots", roots)]
    walk = f"""
static long walk(long i, const long c[{P}_N]) {{
  while (feature[i] >= 0)
    i = (c[feature[i]] <= (long)threshold[i]) ? i + 1 : (long)right[i];
  return (long)label[i];
}}
"""
    if ctrl.automaton is not None:
        extra, letter = _automaton_parts(ctrl, P)
        choose = letter + _AUTOMATON_TREE_CHOOSE
        defs = f"#define NCELLS {N}L\n"
    else:
        extra = [_array("uint8_t", "initial", np.asarray(ctrl.initial, np.uint8))]
        choose = f"""
/* the tree of the current memory: an input index (>= 0), -1: a reach goal is reached (the
 * memory stays), -2: losing */
static long choose({name}_state *s, const double x[{P}_N], const long c[{P}_N], long cell) {{
  (void)x;
  (void)cell;
  int m = s->memory;
  if (m < 0) {{
    for (m = 0; m < NMEM; ++m)
      if (initial[m] && walk((long)roots[m], c) != -3) break;
    if (m == NMEM) return -2;
  }}
  long l = walk((long)roots[m], c);
  if (l == -3) return -2;
  if (l < 0) {{
    s->memory = m;
    return -1;
  }}
  s->memory = (int)(l % STRIDE);
  return l / STRIDE;
}}
"""
        defs = f"#define NMEM {K}\n#define STRIDE {int(stride)}L\n"
    src = [f"""/* {name}.c: generated by dqverify (see {name}.h): a compressed controller, a decision
 * tree per memory value over the cells' integer coordinates (its leaves: an input, DONE or
 * LOSING). */
#include <math.h>
#include <stdint.h>
#include "{name}.h"
{_monitor_include(name, monitor)}
{defs}""", *_grid_arrays(g, _ctype(g.npts)), _array("double", "inputs", ctrl.inputs), *tables,
           f"\n{_PY_MOD}\n{_coords_text(P)}\n{_cell_text(name, P)}{walk}", *extra,
           choose.replace("NAME", name).replace("PFX", P), _step_text(name, P, monitor is not None)]
    return _write(folder, name, header, "".join(src), ctrl, monitor)


def write_monitor_c(model, folder, name: str = "dqv") -> list:
    """``folder/name_monitor.h`` and ``folder/name_monitor.c``: the runtime monitor of
    :mod:`dqverify.games.monitor` in C — ``name_predict`` recomputes the successor box of a
    (cell, input) from the model (f and the growth bound as straight-line C from casadi's
    instruction lists, the same RK4 scheme, the same cell rule and widening as
    :meth:`SuccessorModel.predict`), ``name_in_box`` tests a cell against it. Compiled apart
    from the controller, so that its size is counted apart."""
    _check_name(name)
    g = model.grid
    n, nu = g.n, model.inputs.shape[1]
    P = name.upper()
    w = np.asarray(model.margin, np.float64) + TOLERANCE_CELLS * g.eta
    h = float(model.tau) / float(model.substeps)
    parts = [f"""/* {name}_monitor.c: the runtime monitor of {name}.c, generated by dqverify: the
 * successor box of a (cell, input) recomputed from the model. */
#include <math.h>
#include <stdint.h>
#include "{name}_monitor.h"

""", _array("double", "m_first", g.first), _array("double", "m_eta", g.eta),
             _array("double", "m_npts", g.npts.astype(np.float64)),
             _array("uint8_t", "m_periodic", np.asarray(g.periodic_mask, np.uint8)),
             _array("double", "m_inputs", model.inputs), _array("double", "m_widen", w),
             c_function_source(model.rhs_fn, "rhs")]
    if model.discrete:
        parts.append(f"""
static void post(const double x[{n}], const double u[{nu}], double y[{n}]) {{
  rhs(x, u, y);
}}
""")
    else:
        parts.append(_rk4_c("post", "rhs", n, "const double u[%d]" % nu, "u", h,
                            int(model.substeps)))
    if model.radius == "table":
        parts.append(_array("double", "m_radius", model.table))
        radius = f"""
static void radius(const double x[{n}], const double u[{nu}], long j, double r[{n}]) {{
  (void)x;
  (void)u;
  for (int k = 0; k < {n}; ++k) r[k] = m_radius[j * {n} + k];
}}
"""
    else:
        parts.append(_array("double", "m_r0", model.r0))
        parts.append(c_function_source(model.growth_fn, "growth"))
        if model.radius == "map":
            radius = f"""
static void radius(const double x[{n}], const double u[{nu}], long j, double r[{n}]) {{
  (void)j;
  growth(m_r0, x, u, r);
}}
"""
        else:
            parts.append(_rk4_c("growth_flow", "growth", n,
                                f"const double x[{n}], const double u[{nu}]", "x, u", h,
                                int(model.substeps)))
            radius = f"""
static void radius(const double x[{n}], const double u[{nu}], long j, double r[{n}]) {{
  (void)j;
  growth_flow(m_r0, x, u, r);
}}
"""
    parts.append(radius)
    parts.append(_PY_MOD)
    parts.append(f"""
void {name}_predict(const long c[{n}], long j, long lo[{n}], long hi[{n}]) {{
  double x[{n}], y[{n}], r[{n}];
  const double *u = &m_inputs[j * {nu}];
  for (int k = 0; k < {n}; ++k) x[k] = m_first[k] + (double)c[k] * m_eta[k];
  post(x, u, y);
  radius(x, u, j, r);
  for (int k = 0; k < {n}; ++k) {{
    double left = y[k] - r[k] - m_widen[k];
    double right = y[k] + r[k] + m_widen[k];
    double h = m_eta[k] / 2.0;
    double fa = floor((left - m_first[k] + h) / m_eta[k]);
    double fb = floor((right - m_first[k] + h) / m_eta[k]);
    if (!(isfinite(fa) && isfinite(fb))) {{
      fa = 0.0;
      fb = m_npts[k] - 1.0;
    }}
    if (m_periodic[k]) {{
      if (fb - fa + 1.0 >= m_npts[k]) {{
        lo[k] = 0;
        hi[k] = (long)m_npts[k] - 1;
      }} else {{
        double a = py_mod(fa, m_npts[k]);
        lo[k] = (long)a;
        hi[k] = (long)(a + (fb - fa));
      }}
    }} else {{
      lo[k] = (long)(fa < 0.0 ? 0.0 : fa > m_npts[k] - 1.0 ? m_npts[k] - 1.0 : fa);
      hi[k] = (long)(fb < 0.0 ? 0.0 : fb > m_npts[k] - 1.0 ? m_npts[k] - 1.0 : fb);
    }}
  }}
}}

int {name}_in_box(const long c[{n}], const long lo[{n}], const long hi[{n}]) {{
  for (int k = 0; k < {n}; ++k) {{
    long off = c[k] - lo[k];
    if (m_periodic[k]) {{
      long np = (long)m_npts[k];
      off = ((off % np) + np) % np;
    }}
    if (off < 0 || off > hi[k] - lo[k]) return 0;
  }}
  return 1;
}}
""")
    header = f"""/* {name}_monitor.h: the runtime monitor of {name}.c (generated by dqverify). */
#ifndef {P}_MONITOR_H
#define {P}_MONITOR_H

/* the successor box (integer cell coordinates; hi may run past the last cell of a periodic
 * axis) of the cell with coordinates c under input j, recomputed from the model */
void {name}_predict(const long c[{n}], long j, long lo[{n}], long hi[{n}]);
/* 1 iff the cell coordinates c lie in the box [lo, hi] */
int {name}_in_box(const long c[{n}], const long lo[{n}], const long hi[{n}]);

#endif
"""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mh, mc = folder / f"{name}_monitor.h", folder / f"{name}_monitor.c"
    write_atomic(mh, header)
    write_atomic(mc, "".join(parts))
    return [mh, mc]


def _rk4_c(fname, rname, n, extra_decl, extra_args, h, nsub) -> str:
    """``fname(s0, extra, y)``: ``nsub`` classical RK4 steps of length ``h`` of
    ``rname(state, extra..., out)`` (the post's f(x, u), the growth bound's g(r, x, u)), with
    the operations of :func:`dqverify.systems.kernels._rk4_source` in the same order."""
    call = (lambda v: f"{rname}({v}, {extra_args}, ")  # noqa: E731
    return f"""
static void {fname}(const double s0[{n}], {extra_decl}, double y[{n}]) {{
  const double h = {h!r};
  double k1[{n}], k2[{n}], k3[{n}], k4[{n}], t[{n}];
  for (int i = 0; i < {n}; ++i) y[i] = s0[i];
  for (int step = 0; step < {nsub}; ++step) {{
    {call("y")}k1);
    for (int i = 0; i < {n}; ++i) t[i] = y[i] + h / 2 * k1[i];
    {call("t")}k2);
    for (int i = 0; i < {n}; ++i) t[i] = y[i] + h / 2 * k2[i];
    {call("t")}k3);
    for (int i = 0; i < {n}; ++i) t[i] = y[i] + h * k3[i];
    {call("t")}k4);
    for (int i = 0; i < {n}; ++i) y[i] = y[i] + (h / 6) * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
  }}
}}
"""


def object_bytes(c_file, include=None) -> int | None:
    """``.text`` + ``.rodata`` bytes of ``c_file`` compiled by the system C compiler at
    ``-std=c99 -Os`` (what a microcontroller's flash holds), or None where no compiler or no
    ``size`` tool is found, or the compilation fails."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    size = shutil.which("size")
    if cc is None or size is None:
        return None
    c_file = Path(c_file)
    with tempfile.TemporaryDirectory() as tmp:
        obj = Path(tmp) / "a.o"
        r = subprocess.run([cc, "-std=c99", "-Os", "-c", "-I", str(include or c_file.parent),
                            "-o", str(obj), str(c_file)], capture_output=True, timeout=600)
        if r.returncode != 0:
            return None
        out = subprocess.run([size, "-A", str(obj)], capture_output=True, text=True,
                             timeout=60).stdout
    return sum(int(line.split()[1]) for line in out.splitlines()
               if line.startswith((".text", ".rodata")) and len(line.split()) > 1)
