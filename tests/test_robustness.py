"""Robustness and security (docs/security.md): every input gets a verdict or a clear error.

* the hostile corpus (tests/corpus.py) through the CLI: exit 0, 1 or 2 as expected, never
  the internal-error path, never a file outside the output folder;
* injection attempts and random text as expressions and formulas: only DQVerifyError;
* fuzzing: generated spec documents and mutations of them and of every spec in specs/;
* non-finite arithmetic, the resource guard, atomic and reproducible outputs, Ctrl-C,
  determinism across thread counts, the singular-at-zero aircraft dynamics.

Reaching the CLI's last-resort handler ("internal error", exit 3) on any input is a bug.
"""

from __future__ import annotations

import json
import os
import signal
import string
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dqverify.cli import main
from dqverify.errors import DQVerifyError
from dqverify.systems.expr import parse_expression
from dqverify.games.formula import parse_formula
from dqverify.fuzz import MUTATIONS, harmless_variants, mutated, paths, spec_documents, to_toml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from corpus import BASE, CASES  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SPECS = ROOT / "specs"


class Hang(BaseException):
    """Raised by the alarm: a case ran past its bound (not an Exception: nothing catches it)."""


def run_cli(args, cwd, bound_s=300):
    """``main(args)`` run in ``cwd`` under an alarm; (exit code, stderr text)."""
    import contextlib
    import io

    def on_alarm(signum, frame):
        raise Hang(f"dqverify {' '.join(map(str, args))[:200]} ran past {bound_s} s")
    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(bound_s)
    err, out = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        os.chdir(cwd)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            rc = main([str(a) for a in args])
    finally:
        os.chdir(here)
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return rc, err.getvalue()


def assert_clean(rc, err, expect=(0, 1, 2)):
    assert "internal error" not in err and "Traceback" not in err, err[-2000:]
    assert rc in expect, (rc, err[-2000:])
    if rc == 2:
        assert "dqverify: error:" in err, err[-2000:]


def files_under(d: Path) -> set:
    return {p.relative_to(d) for p in d.rglob("*")}


# --------------------------------------------------------------------------- corpus
@pytest.mark.parametrize("name", sorted(CASES))
def test_hostile_corpus(name, tmp_path):
    data, expect = CASES[name]
    work = tmp_path / "work"
    work.mkdir()
    sentinel = tmp_path / "outside"
    sentinel.mkdir()
    (work / "spec.toml").write_bytes(data.replace(b"@ABS@", str(sentinel).encode()))
    rc, err = run_cli(["verify", "spec.toml", "-q", "--max-memory", "4GB"], work)
    assert_clean(rc, err, expect)
    # nothing outside work/out (and the spec): the name never leaves the output folder
    made = files_under(work) - {Path("spec.toml")}
    assert all(p.parts[0] == "out" for p in made), made
    assert files_under(sentinel) == set()
    if rc in (0, 1):
        outs = [p for p in (work / "out").iterdir()]
        assert len(outs) == 1 and outs[0].is_dir() and not outs[0].name.startswith(".")
        rep = json.loads((outs[0] / "report.json").read_text())
        assert rep["nonfinite_pairs"] >= 0


@pytest.mark.parametrize("command", ["check", "conditions"])
@pytest.mark.parametrize("name", sorted(CASES))
def test_hostile_corpus_other_commands(name, command, tmp_path):
    """``check`` and ``conditions`` read the same files: a verdict or a clear error."""
    data, expect = CASES[name]
    (tmp_path / "spec.toml").write_bytes(data.replace(b"@ABS@", str(tmp_path).encode()))
    rc, err = run_cli([command, "spec.toml", "-q"] if command == "conditions"
                      else [command, "spec.toml"], tmp_path)
    assert_clean(rc, err, (0, 1, 2))
    assert files_under(tmp_path) == {Path("spec.toml")}  # neither writes a file


def test_nonfinite_pairs_are_disabled_and_reported(tmp_path, caplog):
    """f is NaN where p < 2 (sqrt of a negative number): those pairs are disabled, counted
    (against casadi's own evaluation of the RK4 post, an independent path), named on
    stderr; the rest still solves."""
    text = BASE.replace('p = "v"', 'p = "v + 1e-9*sqrt(p - 2)"').replace(
        "initial = [0.3, 0.0]", "initial = [3.0, 0.0]").replace(
        '[abstraction]', '[growth_bound]\nkind = "map"\n[growth_bound.expressions]\n'
                         'r_p = "r_p"\nr_q = "r_q"\n[abstraction]')
    (tmp_path / "s.toml").write_text(text)
    rc, err = run_cli(["verify", "s.toml", "--out", "o"], tmp_path)
    assert_clean(rc, err, (0, 1))
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    from dqverify.abstractions.grid import UniformGrid
    from dqverify.io.spec import load_spec
    prob = load_spec(tmp_path / "s.toml")
    grid = UniformGrid.scots(prob.state_lower, prob.state_upper, prob.state_eta)
    U = UniformGrid.scots(prob.input_lower, prob.input_upper, prob.input_eta).centres()
    X = grid.centres()
    excluded = prob.sets["wall"].outer(grid)
    F = prob.system.post_function(prob.tau, prob.substeps)
    bad = 0
    for u in U:
        with np.errstate(all="ignore"):
            Y = np.asarray(F.map(len(X))(X.T, np.repeat(u[:, None], len(X), axis=1))).T
        bad += int((~np.isfinite(Y).all(axis=1) & ~excluded).sum())
    assert bad > 0 and rep["nonfinite_pairs"] == bad
    warned = caplog.text + err  # the warning goes to the log (stderr in the CLI)
    assert "system.dynamics.p" in warned and "non-finite" in warned


def test_nonfinite_everywhere_is_bad_input(tmp_path):
    text = BASE.replace('p = "v"', 'p = "0/0 + v"').replace(
        '[abstraction]', '[growth_bound]\nkind = "map"\n[growth_bound.expressions]\n'
                         'r_p = "r_p"\nr_q = "r_q"\n[abstraction]')
    (tmp_path / "s.toml").write_text(text)
    rc, err = run_cli(["verify", "s.toml", "--out", "o", "-q"], tmp_path)
    assert rc == 2 and "finite post" in err and "[system.dynamics.p]" in err, err


def test_aircraft_singular_at_zero_runs(tmp_path):
    """SCOTS v0.2's aircraft dynamics (1/(60000 v), v in [58, 83]) on a coarse grid: the
    kernels are warmed up inside the state space, so nothing divides by zero."""
    text = """
name = "aircraft_coarse"
[system]
states = ["v", "gam", "h"]
inputs = ["T", "phi"]
[system.parameters]
m = 60000.0
g = 9.81
[system.definitions]
c = "1.25 + 4.2*phi"
[system.dynamics]
v = "(1/m)*(T*cos(phi) - (2.7 + 3.08*c^2)*v^2 - m*g*sin(gam))"
gam = "(1/(m*v))*(T*sin(phi) + 68.6*c*v^2 - m*g*cos(gam))"
h = "v*sin(gam)"
[sampling]
tau = 0.25
substeps = 4
[state_space]
lower = [58, -0.0523598775598299, 0]
upper = [83, 0, 56]
eta = [2.5, 0.0052359877559829, 5.6]
[input_space]
lower = [0, 0]
upper = [32000, 0.1396263401595464]
eta = [32000, 0.0174532925199433]
[sets.target]
boxes = [[[63, 75], "any", [0, 2.5]]]
[specification]
formula = "F target"
initial = [81, -0.01, 55]
[simulation]
max_steps = 400
"""
    (tmp_path / "a.toml").write_text(text)
    rc, err = run_cli(["verify", "a.toml", "--out", "o", "-q"], tmp_path)
    assert_clean(rc, err, (0, 1))
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["states"] > 1000 and rep["nonfinite_pairs"] == 0


# ------------------------------------------------------------ expression language
INJECTIONS = [
    "__import__('os').system('true')", "x.__class__", "x.real", "x[0]", "lambda: x",
    "f'{x}'", "eval('x')", "exec('x')", "x; import os", "x\nimport os", "x \u2212 y",
    "x \uff0b y", "x \u00d7 y", "x \u2217 y", "open('/etc/passwd')", "x if y else x",
    "`x`", "x @ y", "x and y", "not x", "[x]", "{x: 1}", "(x, y)", "x = 1", "x := 1",
    "__builtins__", "globals()", "getattr(x, 'y')", "x ** ** y", "0x10", "1_0",
    "\\x41", "x # comment", "x \\\n + y", "\u0445", "\uff58", "sin\u200b(x)", "x\u00a0+ y",
    "\u202ex", "x.__add__(y)", "().__class__.__bases__", "*x", "**x", "x...", "x..y",
    "import(x)", "yield x", "await x", "x!", "$x", "x ? y : x", "1e", "1e+", ".e1",
]


@pytest.mark.parametrize("text", INJECTIONS)
def test_expression_injection_rejected(text):
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    with pytest.raises(DQVerifyError):
        parse_expression(text, {"x": x, "y": y})


@pytest.mark.parametrize("text", ["__import__('os')", "G.__class__", "F[0]", "a; b",
                                  "lambda: a", "a \u2227 b", "a && && b", "eval(a)", "a -> ",
                                  "X", "U a", "a U", "()", "a b", "!", "a <-> <-> b"])
def test_formula_injection_rejected(text):
    with pytest.raises(DQVerifyError):
        parse_formula(text, {"a", "b"})


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=string.printable, max_size=80))
def test_random_printable_expressions_only_raise_dqverify_errors(text):
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    try:
        parse_expression(text, {"x": x, "u": u, "k": 2.0})
    except DQVerifyError:
        pass


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=string.printable + "\u2212\u00d7\u2227", max_size=80))
def test_random_printable_formulas_only_raise_dqverify_errors(text):
    try:
        parse_formula(text, {"a", "b", "t1"})
    except DQVerifyError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from(["(", ")", "x", "+", "-", "*", "^", "sin(", ",", "2", " "]),
                max_size=400))
def test_random_token_soup_expressions(tokens):
    try:
        parse_expression("".join(tokens), {"x": ca.SX.sym("x")})
    except DQVerifyError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from(["(", ")", "a", "b", "&", "|", "!", "X", "F", "G", "U", "R",
                                 "->", "<->", " "]), max_size=400))
def test_random_token_soup_formulas(tokens):
    try:
        f = parse_formula(" ".join(tokens), {"a", "b"})
        str(f)  # printing (recursive) works on anything the parser accepts
    except DQVerifyError:
        pass


def test_nesting_limits_are_explicit():
    x = ca.SX.sym("x")
    parse_expression("(" * 90 + "x" + ")" * 90, {"x": x})
    with pytest.raises(DQVerifyError, match="nested too deeply"):
        parse_expression("(" * 101 + "x" + ")" * 101, {"x": x})
    parse_formula("(" * 90 + "a" + ")" * 90, {"a"})
    with pytest.raises(DQVerifyError, match="nested too deeply"):
        parse_formula("(" * 500 + "a" + ")" * 500, {"a"})
    with pytest.raises(DQVerifyError, match="nested too deeply"):
        parse_formula(" & ".join(["a"] * 1000), {"a"})


# -------------------------------------------------------------------------- fuzzing
def _fuzz_case(doc_text: str, tmp: Path, verify_pairs=200_000):
    """check, then (when it is small) verify: both must end cleanly."""
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "s.toml").write_text(doc_text)
    rc, err = run_cli(["check", "s.toml", "--max-memory", "2GB"], tmp)
    assert_clean(rc, err, (0, 2))
    if rc != 0:
        return rc, None
    from dqverify.io.spec import load_spec
    p = load_spec(tmp / "s.toml")
    from dqverify.abstractions.grid import UniformGrid
    pairs = (UniformGrid.scots(p.state_lower, p.state_upper, p.state_eta).size
             * UniformGrid.scots(p.input_lower, p.input_upper, p.input_eta).size)
    if p.kind == "uniform" and pairs > verify_pairs:
        return rc, None
    if p.kind == "dynamic" and p.dynamic.guide.kind == "kinodynamic":
        return rc, None  # the hybrid-A* guide alone takes minutes on the vehicle (with progress)
    rc, err = run_cli(["verify", "s.toml", "--out", "o", "-q", "--max-memory", "2GB"], tmp)
    assert_clean(rc, err, (0, 1, 2, 3))
    rep = None
    if rc == 3 and "soundness alarm" in err:
        # before synthesis, no files written: a user growth bound refuted by sampling, or
        # nominal posts whose RK4 error is a sizeable part of a cell (too few substeps)
        assert ("[growth_bound] growth-bound sampling" in err and p.growth_kind in ("map", "ode")) \
            or "[sampling.substeps] integration error" in err, err[-2000:]
        return rc, None
    if rc != 2:
        rep = json.loads((tmp / "o" / "report.json").read_text())
    if rc == 3:  # inconclusive is a verdict with its reason in the report, not a crash
        sim = rep.get("simulation") or {}
        assert sim.get("ok") is False or not rep["controller_check"]["holds"], rep
    return rc, rep


def _only_between_samples(rep, doc) -> bool:
    """The one documented way a valid spec ends inconclusive (docs/soundness.md, limits): the
    real trajectory crosses a set between two samples (the formula is about the sampled
    system; the simulation checks between samples too). True when every reported violation
    lies strictly between sampling instants and the abstraction stayed consistent. Never under
    the guarantee "proven": a crossing between samples is then a soundness alarm, not a limit."""
    if rep is None or (rep.get("between_samples") or {}).get("guarantee") == "proven":
        return False
    sim = rep.get("simulation") or {}
    tau = doc["sampling"]["tau"]
    viol = sim.get("violations") or []
    between = all(abs(v["t"] / tau - round(v["t"] / tau)) > 1e-9 for v in viol)
    return bool(viol) and between and sim.get("abstraction_consistent", False) and \
        rep["controller_check"]["holds"] and (rep.get("model_check") or {}).get("holds", True)


def _only_integration_error(rep, doc) -> bool:
    """The documented limit of the RK4 post (docs/soundness.md, assumptions): the abstraction
    integrates more coarsely than the simulation, and a real sample lands outside the abstract
    successors of its (cell, input) — caught by the simulation (exit 3, "a sample left the
    abstract successors"), never a "holds". The spec fuzzer found one: x' = -x + u/2,
    τ = 0.25 with one RK4 step, G safe."""
    if rep is None or (rep.get("post") or {}).get("method") == "validated":
        return False  # under the validated post the error is in the boxes: never a limit
    sim = rep.get("simulation") or {}
    coarser = doc["sampling"].get("substeps", 10) < sim.get("between_samples", {}).get(
        "substeps_per_period", 0)
    return (coarser and not sim.get("violations") and not sim.get("abstraction_consistent", True)
            and sim.get("reason") == "a sample left the abstract successors of (cell, input)"
            and rep["verdict"] == "inconclusive")


def _mutation_strategy(doc):
    ps = paths(doc)
    return st.tuples(st.sampled_from(MUTATIONS), st.sampled_from(ps),
                     st.text(alphabet=string.printable, max_size=12))


_FUZZ = settings(deadline=None, suppress_health_check=list(HealthCheck),
                 max_examples=int(os.environ.get("DQVERIFY_FUZZ_EXAMPLES", "60")))


@pytest.mark.e2e
@_FUZZ
@given(data=st.data())
def test_fuzz_generated_specs(data, tmp_path_factory):
    doc = data.draw(spec_documents())
    rc0, rep0 = _fuzz_case(to_toml(doc), tmp_path_factory.mktemp("v"))
    # valid: a verdict, an inter-sample violation (documented), or a pre-synthesis alarm of
    # _fuzz_case's kinds (a generated spec may integrate too coarsely: substeps = 1)
    assert rc0 in (0, 1) or _only_between_samples(rep0, doc) or (rc0 == 3 and rep0 is None) \
        or (rc0 == 3 and _only_integration_error(rep0, doc)), "a generated spec is valid"
    kind, path, text = data.draw(_mutation_strategy(doc))
    _fuzz_case(to_toml(mutated(doc, kind, path, text)), tmp_path_factory.mktemp("m"))


@pytest.mark.e2e
@settings(deadline=None, suppress_health_check=list(HealthCheck), max_examples=8)
@given(doc=spec_documents())
def test_harmless_mutations_keep_the_verdict(doc, tmp_path_factory):
    rc0, rep0 = _fuzz_case(to_toml(doc), tmp_path_factory.mktemp("v"))
    for what, text in harmless_variants(doc)[:2]:
        rc, rep = _fuzz_case(text, tmp_path_factory.mktemp("h"))
        assert rc == rc0, what
        if rep0 is None:  # both stopped by the same pre-synthesis alarm, or bad input
            assert rep is None, what
            continue
        for k in ("realizable", "domain_size", "transitions", "states", "initial_cell"):
            assert rep[k] == rep0[k], (what, k)


def _spec_docs():
    import tomllib
    return {p.name: tomllib.loads(p.read_text()) for p in sorted(SPECS.glob("*.toml"))}


@settings(deadline=None, suppress_health_check=list(HealthCheck),
          max_examples=int(os.environ.get("DQVERIFY_FUZZ_EXAMPLES", "120")))
@given(data=st.data())
def test_fuzz_mutations_of_every_spec(data, tmp_path_factory):
    """Mutations of specs/*.toml are validated (``check``): exit 0 or 2, never a crash."""
    docs = _spec_docs()
    name = data.draw(st.sampled_from(sorted(docs)))
    kind, path, text = data.draw(_mutation_strategy(docs[name]))
    tmp = tmp_path_factory.mktemp("s")
    (tmp / "s.toml").write_text(to_toml(mutated(docs[name], kind, path, text)))
    rc, err = run_cli(["check", "s.toml", "--max-memory", "2GB"], tmp)
    assert_clean(rc, err, (0, 2))


@pytest.mark.slow
@settings(deadline=None, suppress_health_check=list(HealthCheck),
          max_examples=int(os.environ.get("DQVERIFY_FUZZ_SLOW_EXAMPLES", "100000")))
@given(data=st.data())
def test_fuzz_slow(data, tmp_path_factory):
    """10⁵ cases (``DQVERIFY_FUZZ_SLOW_EXAMPLES``): generated specs and their mutations
    through check and verify, and mutations of specs/ through check (and verify when
    small)."""
    if data.draw(st.booleans()):
        doc = data.draw(spec_documents())
    else:
        doc = _spec_docs()[data.draw(st.sampled_from(sorted(_spec_docs())))]
    kind, path, text = data.draw(_mutation_strategy(doc))
    _fuzz_case(to_toml(mutated(doc, kind, path, text)), tmp_path_factory.mktemp("f"),
               verify_pairs=50_000)


# ------------------------------------------------------------ guard, files, signals
def test_resource_guard_refuses_quickly_with_the_estimate(tmp_path):
    text = (SPECS / "dcdc_safety.toml").read_text().replace("eta = [0.0005, 0.0005]",
                                                            "eta = [4e-7, 4e-7]")
    (tmp_path / "d.toml").write_text(text)
    t = time.perf_counter()
    rc, err = run_cli(["verify", "d.toml", "--out", "o", "-q", "--max-memory", "19GB"], tmp_path)
    took = time.perf_counter() - t
    assert rc == 2 and "needs about" in err and "10^12 cells" in err and "limit 19 GB" in err
    assert "[state_space.eta]" in err
    assert took < 60  # a bound against a hang, not a timing claim: the guard runs first


def test_check_command_reports_estimate(tmp_path, capsys):
    rc = main(["check", str(SPECS / "vehicle_reach_avoid.toml")])
    out = capsys.readouterr().out
    assert rc == 0 and "well formed" in out and "cells x" in out


def test_max_steps_override(tmp_path):
    (tmp_path / "s.toml").write_text(BASE.replace('formula = "G !wall & F goal"',
                                                  'formula = "G !wall"'))
    rc, err = run_cli(["verify", "s.toml", "--out", "o", "-q", "--max-steps", "7"], tmp_path)
    assert rc == 0, err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["simulation"]["steps"] == 7


def test_plugin_hint_names_the_package(tmp_path):
    text = BASE.replace('[system]\nstates = ["p", "q"]\ninputs = ["v"]\n[system.dynamics]\n'
                        'p = "v"\nq = "-q + 0.5*v"', '[system]\nplugin = "unicycle"')
    (tmp_path / "s.toml").write_text(text)
    env = dict(os.environ, DQVERIFY_NO_PLUGINS="1")
    r = subprocess.run([sys.executable, "-m", "dqverify", "check", "s.toml"], cwd=tmp_path,
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2, r.stderr
    assert "pip install ./plugins/dqverify-unicycle" in r.stderr, r.stderr


def test_outputs_are_atomic_and_reproducible(tmp_path):
    from dqverify.io.files import safe_name, save_npz
    a = {"x": np.arange(10), "y": np.ones((3, 2))}
    save_npz(tmp_path / "a.npz", a)
    time.sleep(1.1)
    save_npz(tmp_path / "b.npz", a)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "a.npz") as z:
        assert (z["x"] == a["x"]).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npz"]  # no temp left
    for bad in ["../../x", "/abs/path", "..", ".", "", "a/b", "a\\b", "x\x00y", "\u202eexe",
                "\t", "~", "x" * 500]:
        s = safe_name(bad)
        assert s and "/" not in s and "\\" not in s and not s.startswith(".") and len(s) <= 80
        assert all(c.isascii() and c.isprintable() for c in s)


def test_interrupted_write_leaves_previous_file(tmp_path):
    from dqverify.io.files import atomic_path, write_atomic
    write_atomic(tmp_path / "r.json", "old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(tmp_path / "r.json") as tmp:
            tmp.write_text("half")
            raise KeyboardInterrupt
    assert (tmp_path / "r.json").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def _default_sigint():
    # a shell without job control starts background jobs with SIGINT ignored, and Python then
    # leaves it ignored (as nohup wants): the Ctrl-C tests give the child the terminal's default
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(args, cwd, env=None, **kw):
    return subprocess.Popen([sys.executable, "-m", "dqverify", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, preexec_fn=_default_sigint, **kw)


def test_ctrl_c_exits_130_promptly(tmp_path):
    """SIGINT during a long run (here the simulation of a million periods) exits 130."""
    (tmp_path / "s.toml").write_text(BASE.replace('formula = "G !wall & F goal"',
                                                  'formula = "G !wall"'))
    p = _cli(["verify", "s.toml", "--out", "o", "--max-steps", "5000000"], tmp_path)
    deadline = time.time() + 240
    while time.time() < deadline:  # wait until the simulation runs
        if (tmp_path / "o").exists():
            break
        time.sleep(0.2)
    time.sleep(3.0)
    t = time.time()
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err[-2000:]
    assert "interrupted" in err and "Traceback" not in err
    assert time.time() - t < 30
    left = {q.name for q in (tmp_path / "o").iterdir()}
    assert not any(n.endswith(".tmp") for n in left), left


def test_unraisable_keyboard_interrupt_is_quiet():
    """Ctrl-C inside a ctypes callback (numba compiling) reaches sys.unraisablehook: no
    traceback is printed for it (the watchdog exits 130); other exceptions go to the old hook."""
    from types import SimpleNamespace
    from dqverify import cli
    seen = []
    hook = cli._quiet_unraisable(seen.append)
    hook(SimpleNamespace(exc_type=KeyboardInterrupt, exc_value=KeyboardInterrupt(),
                         exc_traceback=None, err_msg=None, object=None))
    assert seen == [] and cli._SIGINT_SEEN.is_set()
    cli._SIGINT_SEEN.clear()
    other = SimpleNamespace(exc_type=ValueError, exc_value=ValueError("x"),
                            exc_traceback=None, err_msg=None, object=None)
    hook(other)
    assert seen == [other]


def test_ctrl_c_turned_into_another_exception_still_exits_130(monkeypatch, capsys):
    """numba's compiler, interrupted half way, can raise a KeyError from its dispatch table
    instead of the KeyboardInterrupt (seen in CI). The handler records the interrupt in the
    main thread before raising, so the run ends "interrupted", exit 130, not "internal error";
    without the record (the fault: Python's default handler) the same run is a bug report."""
    import signal
    from dqverify import cli

    def compile_interrupted(args):
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass  # swallowed, as the compiler's cleanup does: the KeyError has no context
        else:
            raise AssertionError("the signal did not arrive")
        raise KeyError("(Array(int16, 2, 'C'), ...)")

    monkeypatch.setattr(cli, "_plugins", lambda: compile_interrupted(None))
    old = signal.getsignal(signal.SIGINT)
    try:
        cli._SIGINT_SEEN.clear()
        signal.signal(signal.SIGINT, cli._record_and_raise)
        assert cli.main(["plugins"]) == cli.EXIT_INTERRUPTED
        assert "interrupted" in capsys.readouterr().err
        cli._SIGINT_SEEN.clear()
        signal.signal(signal.SIGINT, signal.default_int_handler)  # the fault
        assert cli.main(["plugins"]) == cli.EXIT_INTERNAL
        assert "internal error" in capsys.readouterr().err
    finally:
        signal.signal(signal.SIGINT, old)
        cli._SIGINT_SEEN.clear()


@pytest.mark.e2e
def test_determinism_across_thread_counts(tmp_path):
    """Two runs, NUMBA_NUM_THREADS = 1 and 2: identical report (timings and memory figures aside)
    and byte-identical controller files."""
    spec = SPECS / "integrator_patrol_dynamic.toml"
    reps, ctrls = [], []
    for threads in ("1", "2"):
        out = tmp_path / f"o{threads}"
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        p = _cli(["verify", str(spec), "--out", str(out), "-q"], tmp_path, env=env)
        _, err = p.communicate(timeout=600)
        assert p.returncode in (0, 1), err[-2000:]
        rep = json.loads((out / "report.json").read_text())
        for k in ("timings", "peak_memory_mb", "files"):
            rep.pop(k, None)
        for sec in rep.values():
            if isinstance(sec, dict):  # and the memory guard's figures (resident memory)
                for k in ("seconds", "timings", "memory_estimate_mb", "memory_bound_mb"):
                    sec.pop(k, None)
        reps.append(rep)
        ctrls.append((out / "controller.npz").read_bytes())
    assert reps[0] == reps[1]
    assert ctrls[0] == ctrls[1]


@pytest.mark.e2e
def test_ctrl_c_inside_compiled_kernels(tmp_path):
    """SIGINT at several moments of a run dominated by numba kernels (the DC-DC converter at
    η = 2·10⁻⁴: 4·10⁶ cells): always exit 130 (or 0 if the run had already ended), never the
    internal-error path (numba re-raises the interrupt as a SystemError)."""
    text = (SPECS / "dcdc_safety.toml").read_text().replace("eta = [0.0005, 0.0005]",
                                                            "eta = [0.0002, 0.0002]")
    (tmp_path / "d.toml").write_text(text)
    codes = []
    for delay in (1.5, 2.5, 3.5, 4.5):
        p = _cli(["verify", "d.toml", "--out", f"o{delay}"], tmp_path)
        time.sleep(delay)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
        assert "internal error" not in err and "Traceback" not in err, err[-2000:]
        assert p.returncode in (130, 0), (delay, p.returncode, err[-2000:])
        codes.append(p.returncode)
    assert 130 in codes


def test_simulation_stops_on_a_nonfinite_state(monkeypatch):
    """The real dynamics blowing up (here: a patched integrator returning NaN) ends the
    simulation with a message, not a crash or a silent "holds"."""
    import dqverify as dq
    sol = dq.solve(dq.problem_from_toml(BASE), simulate=False)
    real = sol.kernels.trace

    def blows_up(x, u, tau, sub, points):
        out = real(x, u, tau, sub, points)
        out[-1] = np.nan
        return out
    monkeypatch.setattr(sol.kernels, "trace", blows_up)
    tr = sol.simulate()
    assert not tr.ok and "non-finite" in tr.reason and len(tr.states) == 1


@pytest.mark.parametrize("x0", [0.0, 10.0, 20.0, -10.0, 1e15, 9.99, -3.0])
def test_periodic_initial_state_on_the_boundary(x0):
    """Found by the red team: a periodic coordinate's lower edge (and any value that wraps
    to it) has a cell; it used to be "outside", so a winning spec said unrealizable."""
    import dqverify as dq
    p = dq.build_problem(states=["x"], inputs=["u"], dynamics={"x": "u"}, tau=0.5, substeps=4,
                         state_space={"lower": [0.0], "upper": [10.0], "eta": [0.1],
                                      "periodic": [True]},
                         input_space={"lower": [-1.0], "upper": [1.0], "eta": [0.5]},
                         sets={"b": [[[9.0, 10.0]]]}, formula="F b", initial=[x0])
    sol = dq.solve(p)
    assert sol.initial_cell >= 0 and sol.verdict == "holds", sol.report
