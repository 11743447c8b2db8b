"""casadi SX instruction lists → straight-line Python source for numba.

A casadi ``Function`` built from SX expressions is a flat list of
instructions over a work vector (``Function.instruction_id/input/output/
constant``). :func:`scalar_function_source` turns it into a Python function of
scalar arguments returning a tuple, which numba compiles to machine code and
inlines into batch loops (see :mod:`dqverify.systems.kernels`). The same instruction
list drives the interval evaluator of :mod:`dqverify.systems.interval`, so both paths
read one representation of ``f``.
"""

from __future__ import annotations

import casadi as ca

from ..errors import KernelError

__all__ = ["instructions", "scalar_function_source", "c_function_source", "dense_element",
           "OPS", "OP_NAMES"]

OPS = {name: getattr(ca, name) for name in dir(ca) if name.startswith("OP_")}
_NAME = {v: k for k, v in OPS.items()}
#: operation code -> casadi's name ("OP_ADD", ...)
OP_NAMES = _NAME

# op -> format with {0}, {1} for the operands
_BINARY = {
    ca.OP_ADD: "({0} + {1})",
    ca.OP_SUB: "({0} - {1})",
    ca.OP_MUL: "({0} * {1})",
    ca.OP_DIV: "({0} / {1})",
    ca.OP_POW: "math.pow({0}, {1})",
    ca.OP_CONSTPOW: "math.pow({0}, {1})",
    ca.OP_LT: "(1.0 if {0} < {1} else 0.0)",
    ca.OP_LE: "(1.0 if {0} <= {1} else 0.0)",
    ca.OP_EQ: "(1.0 if {0} == {1} else 0.0)",
    ca.OP_NE: "(1.0 if {0} != {1} else 0.0)",
    ca.OP_AND: "(1.0 if ({0} != 0.0 and {1} != 0.0) else 0.0)",
    ca.OP_OR: "(1.0 if ({0} != 0.0 or {1} != 0.0) else 0.0)",
    ca.OP_FMOD: "math.fmod({0}, {1})",
    ca.OP_COPYSIGN: "math.copysign({0}, {1})",
    ca.OP_IF_ELSE_ZERO: "({1} if {0} != 0.0 else 0.0)",
    # casadi's fmin/fmax are C's: a NaN operand is ignored (Python's min/max would keep a
    # NaN in first place and drop one in second place)
    ca.OP_FMIN: "({1} if {0} != {0} else ({0} if {1} != {1} else min({0}, {1})))",
    ca.OP_FMAX: "({1} if {0} != {0} else ({0} if {1} != {1} else max({0}, {1})))",
    ca.OP_ATAN2: "math.atan2({0}, {1})",
    ca.OP_HYPOT: "math.hypot({0}, {1})",
}
_UNARY = {
    ca.OP_ASSIGN: "{0}",
    ca.OP_NEG: "(-{0})",
    ca.OP_EXP: "math.exp({0})",
    ca.OP_LOG: "math.log({0})",
    ca.OP_SQRT: "math.sqrt({0})",
    ca.OP_SQ: "({0} * {0})",
    ca.OP_TWICE: "(2.0 * {0})",
    ca.OP_SIN: "math.sin({0})",
    ca.OP_COS: "math.cos({0})",
    ca.OP_TAN: "math.tan({0})",
    ca.OP_ASIN: "math.asin({0})",
    ca.OP_ACOS: "math.acos({0})",
    ca.OP_ATAN: "math.atan({0})",
    ca.OP_NOT: "(1.0 if {0} == 0.0 else 0.0)",
    ca.OP_FLOOR: "np.floor({0})",  # a float, inf/NaN kept (math.floor would give an int)
    ca.OP_CEIL: "np.ceil({0})",
    ca.OP_FABS: "abs({0})",
    ca.OP_SIGN: "(1.0 if {0} > 0.0 else (-1.0 if {0} < 0.0 else {0} * 0.0))",  # NaN stays NaN
    ca.OP_ERF: "math.erf({0})",
    ca.OP_INV: "(1.0 / {0})",
    ca.OP_SINH: "math.sinh({0})",
    ca.OP_COSH: "math.cosh({0})",
    ca.OP_TANH: "math.tanh({0})",
    ca.OP_ASINH: "math.asinh({0})",
    ca.OP_ACOSH: "math.acosh({0})",
    ca.OP_ATANH: "math.atanh({0})",
    ca.OP_LOG1P: "math.log1p({0})",
    ca.OP_EXPM1: "math.expm1({0})",
}


def dense_element(sp, nz: int) -> int:
    """The dense (column-major) element of nonzero ``nz`` of the sparsity ``sp``: how the
    instructions' input and output indices map to the flat arrays of every generator."""
    return int(sp.row()[nz] + sp.get_col()[nz] * sp.size1())


def instructions(fn: ca.Function):
    """The instruction list of an SX Function as tuples (op, out, in, const)."""
    if not fn.is_a("SXFunction"):
        raise KernelError(f"{fn.name()} is not an SX function; only SX expressions can be compiled")
    out = []
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        const = fn.instruction_constant(k) if op == ca.OP_CONST else None
        out.append((op, tuple(fn.instruction_output(k)), tuple(fn.instruction_input(k)), const))
    return out


#: operations whose result jumps (or whose derivative casadi gives as 0 across a jump)
JUMPS = {ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil", ca.OP_SIGN: "sign", ca.OP_LT: "<",
         ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!=", ca.OP_NOT: "!", ca.OP_AND: "and",
         ca.OP_OR: "or", ca.OP_FMOD: "fmod", ca.OP_COPYSIGN: "copysign",
         ca.OP_IF_ELSE_ZERO: "if_else"}


#: operations with a kink (a jump in some derivative) besides the jumps: a Taylor bound over them
#: needs derivatives that casadi's (sign, branch by branch) do not give
KINKS = {**JUMPS, ca.OP_FABS: "fabs", ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax"}


def jumps_in(fn: ca.Function, arg: int = 0, ops=None) -> list:
    """The discontinuous operations of an SX Function whose operands depend on its input
    ``arg`` (a forward pass over the instruction list): where the function may jump in that
    input, so that a Jacobian (casadi differentiates them as 0 or branch by branch) bounds
    nothing. Returns their names, in order, without repeats. ``ops`` (default :data:`JUMPS`):
    the operations looked for (:data:`KINKS` for the non-smooth ones)."""
    ops = JUMPS if ops is None else ops
    dep, found = {}, []
    for op, o, i, _ in instructions(fn):
        if op == ca.OP_INPUT:
            dep[o[0]] = i[0] == arg
            continue
        if op == ca.OP_OUTPUT:
            continue
        d = any(dep.get(w, False) for w in i)
        if op == ca.OP_IF_ELSE_ZERO:
            d_cond = dep.get(i[0], False)
            if d_cond and ops[op] not in found:
                found.append(ops[op])
        elif d and op in ops and ops[op] not in found:
            found.append(ops[op])
        for w in o:
            dep[w] = d
    return found


def _const(v: float) -> str:
    r = repr(float(v))
    if r in ("inf", "-inf", "nan"):
        return {"inf": "math.inf", "-inf": "(-math.inf)", "nan": "math.nan"}[r]
    return r


def scalar_function_source(fn: ca.Function, name: str, arg_names: list) -> str:
    """Python source of ``def name(*scalars) -> tuple`` computing ``fn``.

    ``arg_names[i][k]`` is the Python name of element k of input i. All
    outputs are concatenated (column-major nonzeros, structural zeros as 0.0)
    into one returned tuple.
    """
    sizes_in = [fn.sparsity_in(i) for i in range(fn.n_in())]
    for i, sp in enumerate(sizes_in):
        if len(arg_names[i]) != sp.numel():
            raise KernelError(f"input {i} of {fn.name()} has {sp.numel()} elements, "
                              f"got {len(arg_names[i])} names")
    # output element offsets in the flat tuple
    offsets, total = [], 0
    for i in range(fn.n_out()):
        offsets.append(total)
        total += fn.sparsity_out(i).numel()
    rows_out = [fn.sparsity_out(i) for i in range(fn.n_out())]

    flat = [f"_a{i}_{k}" for i in range(fn.n_in()) for k in range(sizes_in[i].numel())]
    params = [a for names in arg_names for a in names]
    lines = [f"def {name}({', '.join(params)}):"]
    for t in range(total):
        lines.append(f"    o{t} = 0.0")
    for op, o, i, c in instructions(fn):
        if op == ca.OP_INPUT:
            # i = (input index, nonzero index); map nonzero to dense element
            elem = dense_element(sizes_in[i[0]], i[1])
            lines.append(f"    w{o[0]} = {arg_names[i[0]][elem]}")
        elif op == ca.OP_OUTPUT:
            elem = offsets[o[0]] + dense_element(rows_out[o[0]], o[1])
            lines.append(f"    o{elem} = w{i[0]}")
        elif op == ca.OP_CONST:
            lines.append(f"    w{o[0]} = {_const(c)}")
        elif op in _BINARY:
            lines.append(f"    w{o[0]} = " + _BINARY[op].format(f"w{i[0]}", f"w{i[1]}"))
        elif op in _UNARY:
            lines.append(f"    w{o[0]} = " + _UNARY[op].format(f"w{i[0]}"))
        else:
            raise KernelError(f"casadi operation {_NAME.get(op, op)} is not supported by the "
                              f"numba code generator (function {fn.name()})")
    del flat
    outs = ", ".join(f"o{t}" for t in range(total))
    lines.append(f"    return ({outs}{',' if total == 1 else ''})")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------ C99
# The same instruction list as straight-line C (the runtime monitor and the automaton sets of
# dqverify.io.ccode): math.h's functions, which casadi's own C code generator also calls, so a
# function computes what casadi computes; comparisons give 1.0 or 0.0 as casadi's.
_C_BINARY = {
    ca.OP_ADD: "({0} + {1})", ca.OP_SUB: "({0} - {1})", ca.OP_MUL: "({0} * {1})",
    ca.OP_DIV: "({0} / {1})", ca.OP_POW: "pow({0}, {1})", ca.OP_CONSTPOW: "pow({0}, {1})",
    ca.OP_LT: "({0} < {1} ? 1.0 : 0.0)", ca.OP_LE: "({0} <= {1} ? 1.0 : 0.0)",
    ca.OP_EQ: "({0} == {1} ? 1.0 : 0.0)", ca.OP_NE: "({0} != {1} ? 1.0 : 0.0)",
    ca.OP_AND: "(({0} != 0.0 && {1} != 0.0) ? 1.0 : 0.0)",
    ca.OP_OR: "(({0} != 0.0 || {1} != 0.0) ? 1.0 : 0.0)",
    ca.OP_FMOD: "fmod({0}, {1})", ca.OP_COPYSIGN: "copysign({0}, {1})",
    ca.OP_IF_ELSE_ZERO: "({0} != 0.0 ? {1} : 0.0)", ca.OP_FMIN: "fmin({0}, {1})",
    ca.OP_FMAX: "fmax({0}, {1})", ca.OP_ATAN2: "atan2({0}, {1})", ca.OP_HYPOT: "hypot({0}, {1})",
}
_C_UNARY = {
    ca.OP_ASSIGN: "{0}", ca.OP_NEG: "(-{0})", ca.OP_EXP: "exp({0})", ca.OP_LOG: "log({0})",
    ca.OP_SQRT: "sqrt({0})", ca.OP_SQ: "({0} * {0})", ca.OP_TWICE: "(2.0 * {0})",
    ca.OP_SIN: "sin({0})", ca.OP_COS: "cos({0})", ca.OP_TAN: "tan({0})", ca.OP_ASIN: "asin({0})",
    ca.OP_ACOS: "acos({0})", ca.OP_ATAN: "atan({0})", ca.OP_NOT: "({0} == 0.0 ? 1.0 : 0.0)",
    ca.OP_FLOOR: "floor({0})", ca.OP_CEIL: "ceil({0})", ca.OP_FABS: "fabs({0})",
    ca.OP_SIGN: "({0} > 0.0 ? 1.0 : ({0} < 0.0 ? -1.0 : {0} * 0.0))", ca.OP_ERF: "erf({0})",
    ca.OP_INV: "(1.0 / {0})", ca.OP_SINH: "sinh({0})", ca.OP_COSH: "cosh({0})",
    ca.OP_TANH: "tanh({0})", ca.OP_ASINH: "asinh({0})", ca.OP_ACOSH: "acosh({0})",
    ca.OP_ATANH: "atanh({0})", ca.OP_LOG1P: "log1p({0})", ca.OP_EXPM1: "expm1({0})",
}


def _c_const(v: float) -> str:
    r = repr(float(v))
    return {"inf": "INFINITY", "-inf": "(-INFINITY)", "nan": "NAN"}.get(r, r)


def c_function_source(fn: ca.Function, name: str) -> str:
    """C99 source of ``static void name(const double *a0, ..., double *out)`` computing
    ``fn``: input i is the dense column-major array ``a<i>``, the outputs concatenated (dense,
    structural zeros as 0.0) into ``out``. Only ``<math.h>``; no allocation."""
    sizes_in = [fn.sparsity_in(i) for i in range(fn.n_in())]
    offsets, total = [], 0
    for i in range(fn.n_out()):
        offsets.append(total)
        total += fn.sparsity_out(i).numel()
    params = [f"const double *a{i}" for i in range(fn.n_in())] + ["double *out"]
    body = [f"  out[{t}] = 0.0;" for t in range(total)]
    used = set()
    for op, o, i, c in instructions(fn):
        if op == ca.OP_OUTPUT:
            elem = offsets[o[0]] + dense_element(fn.sparsity_out(o[0]), o[1])
            body.append(f"  out[{elem}] = w{i[0]};")
            continue
        w = f"w{o[0]}"
        used.add(o[0])
        if op == ca.OP_INPUT:
            rhs = f"a{i[0]}[{dense_element(sizes_in[i[0]], i[1])}]"
        elif op == ca.OP_CONST:
            rhs = _c_const(c)
        elif op in _C_BINARY:
            rhs = _C_BINARY[op].format(f"w{i[0]}", f"w{i[1]}")
        elif op in _C_UNARY:
            rhs = _C_UNARY[op].format(f"w{i[0]}")
        else:
            raise KernelError(f"casadi operation {_NAME.get(op, op)} is not supported by the "
                              f"C code generator (function {fn.name()})")
        body.append(f"  {w} = {rhs};")
    decl = [f"  double {', '.join(f'w{k}' for k in sorted(used))};"] if used else []
    unused = [f"  (void)a{i};" for i in range(fn.n_in())]
    return (f"static void {name}({', '.join(params)}) {{\n" + "\n".join(unused + decl + body)
            + "\n}\n")
