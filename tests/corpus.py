"""A corpus of hostile spec files: each must end with exit 0, 1 or 2, never a traceback,
a hang or a file outside the output folder (see docs/security.md).

``CASES`` maps a case name to ``(file contents as bytes, expected exit codes)``; ``@ABS@``
stands for an absolute folder outside the run's folder (the test puts one there). The
contents are built from :data:`BASE`, a small valid spec, and from the DC-DC spec's box.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

BASE = textwrap.dedent("""
    name = "base"
    [system]
    states = ["p", "q"]
    inputs = ["v"]
    [system.dynamics]
    p = "v"
    q = "-q + 0.5*v"
    [sampling]
    tau = 0.5
    substeps = 4
    [state_space]
    lower = [0, -1]
    upper = [4, 1]
    eta = [0.2, 0.2]
    [input_space]
    lower = [-1]
    upper = [1]
    eta = [0.5]
    [sets.goal]
    boxes = [[[3.5, 4.0], "any"]]
    [sets.wall]
    boxes = [[[1.9, 2.1], [0.5, 1.0]]]
    [specification]
    formula = "G !wall & F goal"
    initial = [0.3, 0.0]
    [abstraction]
    exclude = ["wall"]
    """)

BAD = (2,)
ANY = (0, 1, 2)
RUNS = (0, 1)


def _sub(old, new, text=BASE):
    assert old in text, old
    return text.replace(old, new, 1)


def _dyn(p, q="-q + 0.5*v"):
    return _sub('p = "v"\nq = "-q + 0.5*v"', f'p = "{p}"\nq = "{q}"')


def _case(text, expect):
    return (text.encode() if isinstance(text, str) else text, expect)


def _build():
    c = {}
    # -- reading and decoding ---------------------------------------------------------
    c["binary"] = _case(bytes(range(256)) * 40, BAD)
    c["latin1"] = _case(BASE.replace('name = "base"', 'name = "base"\ndescription = "caf\u00e9"')
                        .encode("latin-1"), BAD)
    c["utf16"] = _case(BASE.encode("utf-16"), BAD)
    c["nul_byte"] = _case(BASE.replace("[sampling]", "[sampling]\x00"), BAD)
    c["oversize"] = _case(BASE + "#" + "x" * (2 << 20) + "\n", BAD)
    c["empty"] = _case(b"", BAD)
    c["toml_error"] = _case(BASE + "\n[sampling]\ntau = 1\n", BAD)  # duplicate table
    c["toml_nested_5000"] = _case(BASE.replace('name = "base"', 'name = "base"\ndescription = '
                                               + "[" * 5000 + "]" * 5000), BAD)
    c["toml_nested_inline_5000"] = _case(BASE.replace('name = "base"', 'name = "base"\nx = '
                                                      + "{a=" * 5000 + "1" + "}" * 5000), BAD)
    c["not_a_table_root"] = _case("system = 3\n", BAD)
    # -- expressions ------------------------------------------------------------------
    c["expr_nested_5000"] = _case(_dyn("(" * 5000 + "v" + ")" * 5000), BAD)
    c["expr_unary_5000"] = _case(_dyn("-" * 5000 + "v"), BAD)
    c["expr_power_chain"] = _case(_dyn("^".join(["v"] * 3000)), BAD)
    c["expr_200k_terms"] = _case(_dyn("+".join(["v"] * 200_000)), BAD)
    c["expr_overflow_literal"] = _case(_dyn("1e309*p + v"), BAD)
    c["expr_inf_everywhere"] = _case(_dyn("9^9^9^9*v + 9^9^9^9"), BAD)
    c["expr_nan_everywhere"] = _case(_dyn("0/0"), BAD)
    c["expr_nan_partly"] = _case(_dyn("v + sqrt(p - 2)*0"), RUNS)  # NaN where p < 2
    c["expr_singular_outside"] = _case(_dyn("v + 0.001/(p + 10)"), RUNS)  # singular at -10
    c["expr_unknown_function"] = _case(_dyn("system(v)"), BAD)
    for k, src in enumerate([
            "__import__('os').system('touch PWNED')", "v.__class__", "v[0]", "lambda: v",
            "f\"{v}\"", "eval('v')", "exec('v')", "v; import os", "v\n", "v \u2212 p",
            "v \uff0b p", "v \u00d7 p", "open('x')", "v if p else q", "`v`", "v @ p",
            "v and p", "[v]", "{v}", "v, p", "v = 1", "__builtins__", "globals()",
            "v ** ** p", "1__0", "0x10 * v", "1_000 * v", "\u0076"]):
        expect = RUNS if src == "\u0076" else BAD  # a plain "v" written as a unicode escape
        c[f"expr_injection_{k}"] = _case(_dyn(src.replace("\\", "\\\\").replace('"', '\\"')),
                                         expect)
    # -- formulas ---------------------------------------------------------------------
    c["formula_nested_10000"] = _case(_sub('formula = "G !wall & F goal"',
                                           'formula = "' + "(" * 10000 + "goal" + ")" * 10000
                                           + '"'), BAD)
    c["formula_not_10000"] = _case(_sub('formula = "G !wall & F goal"',
                                        'formula = "' + "!" * 10000 + 'goal"'), BAD)
    c["formula_and_20000"] = _case(_sub('formula = "G !wall & F goal"',
                                        'formula = "' + " & ".join(["F goal"] * 20000) + '"'), BAD)
    c["formula_until_chain"] = _case(_sub('formula = "G !wall & F goal"',
                                          'formula = "' + " U ".join(["goal"] * 5000) + '"'), BAD)
    c["formula_injection"] = _case(_sub('formula = "G !wall & F goal"',
                                        'formula = "__import__(\'os\')"'), BAD)
    c["formula_unknown_set"] = _case(_sub('formula = "G !wall & F goal"',
                                          'formula = "F nowhere"'), BAD)
    # -- sizes and limits -------------------------------------------------------------
    dcdc_box = 'lower = [1.15, 5.45]\nupper = [1.55, 5.85]\neta = [4e-7, 4e-7]'
    c["grid_1e12_cells"] = _case(_sub('lower = [0, -1]\nupper = [4, 1]\neta = [0.2, 0.2]',
                                      dcdc_box).replace("initial = [0.3, 0.0]",
                                                        "initial = [1.2, 5.6]")
                                 .replace('boxes = [[[3.5, 4.0], "any"]]',
                                          'boxes = [[[1.5, 1.55], "any"]]')
                                 .replace("boxes = [[[1.9, 2.1], [0.5, 1.0]]]",
                                          "boxes = [[[1.3, 1.31], [5.5, 5.51]]]"), BAD)
    c["input_eta_1e-7"] = _case(_sub("eta = [0.5]", "eta = [1e-7]"), BAD)
    c["eta_denormal"] = _case(_sub("eta = [0.2, 0.2]", "eta = [1e-300, 0.2]"), BAD)
    c["bounds_huge"] = _case(_sub("upper = [4, 1]", "upper = [1e308, 1]"), BAD)
    c["substeps_1e9"] = _case(_sub("substeps = 4", "substeps = 1e9"), BAD)
    c["max_steps_1e10"] = _case(BASE + "[simulation]\nmax_steps = 1e10\n", BAD)
    c["sim_substeps_1e9"] = _case(BASE + "[simulation]\nsubsteps = 1000000000\n", BAD)
    c["tau_huge"] = _case(_sub("tau = 0.5", "tau = 1e300"), BAD)
    c["tau_nan"] = _case(_sub("tau = 0.5", "tau = nan"), BAD)
    c["tau_negative"] = _case(_sub("tau = 0.5", "tau = -0.5"), BAD)
    c["eta_zero"] = _case(_sub("eta = [0.2, 0.2]", "eta = [0, 0.2]"), BAD)
    c["bounds_swapped"] = _case(_sub("lower = [0, -1]", "lower = [5, -1]"), BAD)
    c["bounds_inf"] = _case(_sub("upper = [4, 1]", "upper = [inf, 1]"), BAD)
    c["many_states"] = _case(
        "name='big'\n[system]\nstates=[" + ",".join(f'"s{k}"' for k in range(200))
        + ']\ninputs=["v"]\n[system.dynamics]\n'
        + "".join(f's{k} = "v"\n' for k in range(200))
        + "[sampling]\ntau=0.1\n[state_space]\nlower=[" + ",".join(["0"] * 200)
        + "]\nupper=[" + ",".join(["1"] * 200) + "]\neta=[" + ",".join(["1"] * 200)
        + ']\n[input_space]\nlower=[0]\nupper=[1]\neta=[1]\n[specification]\nformula="true"\n',
        BAD)
    c["many_sets"] = _case(BASE + "".join(f"[sets.s{k}]\nboxes = [[[0, 1], [0, 1]]]\n"
                                          for k in range(3000)), BAD)
    # -- initial states ---------------------------------------------------------------
    c["initial_outside"] = _case(_sub("initial = [0.3, 0.0]", "initial = [7.0, 0.0]"), BAD)
    c["initial_excluded"] = _case(_sub("initial = [0.3, 0.0]", "initial = [2.0, 0.8]"), BAD)
    c["initial_dim"] = _case(_sub("initial = [0.3, 0.0]", "initial = [0.3]"), BAD)
    c["initial_nan"] = _case(_sub("initial = [0.3, 0.0]", "initial = [nan, 0.0]"), BAD)
    c["initial_string"] = _case(_sub("initial = [0.3, 0.0]", 'initial = "origin"'), BAD)
    # -- output paths -----------------------------------------------------------------
    for k, nm in enumerate(["../../escape", "@ABS@/escape", "..", ".", "",
                            "a/b", "a\\\\b", "nul\\u0000x", "tab\\tname", "~/home",
                            "con", "x" * 300, "\\u202egnp.exe"]):
        c[f"name_{k}"] = _case(_sub('name = "base"', f'name = "{nm}"'), RUNS)
    c["name_not_string"] = _case(_sub('name = "base"', "name = 3"), BAD)
    # -- wrong types and values -------------------------------------------------------
    c["lower_string"] = _case(_sub("lower = [0, -1]", 'lower = "abc"'), BAD)
    c["eta_bool"] = _case(_sub("eta = [0.2, 0.2]", "eta = [true, 0.2]"), BAD)
    c["states_dup"] = _case(_sub('states = ["p", "q"]', 'states = ["p", "p"]'), BAD)
    c["set_box_nan"] = _case(_sub("boxes = [[[3.5, 4.0], \"any\"]]",
                                  "boxes = [[[nan, 4.0], \"any\"]]"), BAD)
    c["set_box_inf"] = _case(_sub("boxes = [[[3.5, 4.0], \"any\"]]",
                                  "boxes = [[[3.5, inf], \"any\"]]"), RUNS)
    c["set_box_swapped"] = _case(_sub("boxes = [[[3.5, 4.0], \"any\"]]",
                                      "boxes = [[[4.0, 3.5], \"any\"]]"), BAD)
    c["parameter_nan"] = _case(_sub("[system.dynamics]", "[system.parameters]\nk = nan\n"
                                    "[system.dynamics]"), BAD)
    c["definition_cycle"] = _case(_sub("[system.dynamics]", "[system.definitions]\na = \"b\"\n"
                                       "b = \"a\"\n[system.dynamics]"), BAD)
    c["growth_expr_bad"] = _case(BASE + '[growth_bound]\nkind = "map"\n[growth_bound.'
                                        'expressions]\nr_p = "import os"\n', BAD)
    c["growth_kind_list"] = _case(BASE + '[growth_bound]\nkind = ["map"]\n', BAD)
    c["exclude_unhashable"] = _case(_sub('exclude = ["wall"]', 'exclude = [["wall"]]'), BAD)
    c["semantics_list"] = _case(_sub('exclude = ["wall"]', 'semantics = [1]'), BAD)
    c["kind_table"] = _case(_sub('exclude = ["wall"]', 'kind = {a = 1}'), BAD)
    # -- plugins ----------------------------------------------------------------------
    c["plugin_missing"] = _case(_sub('[system]\nstates = ["p", "q"]\ninputs = ["v"]\n'
                                     '[system.dynamics]\np = "v"\nq = "-q + 0.5*v"',
                                     '[system]\nplugin = "pendulum"'), BAD)
    c["plugin_not_string"] = _case(_sub('[system]\nstates = ["p", "q"]\ninputs = ["v"]\n'
                                        '[system.dynamics]\np = "v"\n'
                                        'q = "-q + 0.5*v"', '[system]\nplugin = ["x"]'), BAD)
    # -- found by an independent red team (constant formulas, growth bounds, guides) -------
    for k, f in enumerate(["G true", "F true", "G F true", "false U true", "G !false",
                           "G (true -> F goal)", "G !wall & G F true"]):
        c[f"formula_constant_{k}"] = _case(_sub('formula = "G !wall & F goal"',
                                                f'formula = "{f}"'), RUNS)
    growth = '[growth_bound]\nkind = "map"\n[growth_bound.expressions]\n'
    c["growth_negative"] = _case(BASE + growth + 'r_p = "-r_p"\nr_q = "-r_q"\n', BAD)
    c["growth_nan"] = _case(BASE + growth + 'r_p = "0/0"\n', BAD)
    # wrong (unsound) growth bounds: the sampling of user bounds refutes them (exit 3); the
    # partly negative one claims r = 0 where sign(p - 2) = 0
    c["growth_partly_negative"] = _case(BASE + growth + 'r_p = "r_p*sign(p - 2)"\n', (3,))
    c["growth_zero"] = _case(BASE + growth + 'r_p = "0"\nr_q = "0"\n', (3,))
    dyn = DYNAMIC
    c["guide_resolution_huge"] = _case(dyn.replace('clearance = 0.4',
                                                   'clearance = 0.4\nresolution = 1e6'), BAD)
    c["guide_rrt_iterations"] = _case(dyn.replace('kind = "astar"', 'kind = "rrt_star"')
                                      .replace('clearance = 0.4',
                                               'clearance = 0.4\niterations = 10000000'), BAD)
    c["guide_visit_unbounded"] = _case(dyn.replace('visit = ["t1", "t2"]', 'visit = ["all"]')
                                       + '[sets.all]\nboxes = [["any", "any"]]\n', BAD)
    c["guide_clearance_negative"] = _case(dyn.replace('clearance = 0.4', 'clearance = -5'), ANY)
    c["dynamic_without_table"] = _case(BASE.replace('[abstraction]', '[abstraction]\nkind = "dynamic"'),
                            BAD)
    # -- set constraints and disturbances (#12) -----------------------------------------
    goal = '[sets.goal]\nboxes = [[[3.5, 4.0], "any"]]'
    c["where_out_of_range"] = _case(_sub(goal, goal + '\nwhere = ["p >= 1e309"]'), BAD)
    c["where_folded"] = _case(_sub(goal, goal + '\nwhere = ["p >= p"]'), BAD)
    for k, w in enumerate(["0/0 <= p", "sqrt(-p) < 1", "p^0.5^0.5^0.5 >= 1",
                           "9^9^9^9 > q", "atan2(q, 0) <= 1"]):
        c[f"where_odd_{k}"] = _case(_sub(goal, goal + f'\nwhere = ["{w}"]'), RUNS)
    c["where_input"] = _case(_sub(goal, goal + '\nwhere = ["v > 0"]'), BAD)
    c["where_deep"] = _case(_sub(goal, goal + '\nwhere = ["' + "(" * 5000 + "p" + ")" * 5000
                                 + ' > 1"]'), BAD)
    c["where_many"] = _case(_sub(goal, goal + "\nwhere = [" + ", ".join(['"p > 1"'] * 300)
                                 + "]"), BAD)
    c["where_not_comparison"] = _case(_sub(goal, goal + '\nwhere = ["if_else(p < 1, 1, 0)"]'),
                                      BAD)
    dist = 'q = "-q + 0.5*v"\n[system.disturbance]\n'
    c["disturbance_huge"] = _case(_sub('q = "-q + 0.5*v"\n', dist + 'lower = [-1e308, 0]\n'
                                                               'upper = [1e308, 0]\n'), ANY)
    c["disturbance_inf"] = _case(_sub('q = "-q + 0.5*v"\n', dist + 'lower = [-inf, 0]\n'
                                                              'upper = [0, 0]\n'), BAD)
    c["disturbance_nan"] = _case(_sub('q = "-q + 0.5*v"\n', dist + 'lower = [nan, 0]\n'
                                                              'upper = [0, 0]\n'), BAD)
    c["disturbance_string"] = _case(_sub('inputs = ["v"]\n', 'inputs = ["v"]\n'
                                         'disturbance = "small"\n'), BAD)
    return c


DYNAMIC = (Path(__file__).resolve().parent.parent / "specs"
           / "integrator_patrol_dynamic.toml").read_text()

CASES = _build()
