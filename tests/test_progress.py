"""A first run says it compiles, and compilation is counted as compilation (issue #27)."""

import logging
import time

import dqverify.pipeline as pipeline
import dqverify.symbolic as symbolic
from dqverify.systems.kernels import compile_seconds

from conftest import SPECS


def test_stage_time_excludes_the_compilation_inside_it(monkeypatch):
    clock = iter([10.0, 13.5])  # 3.5 s of numba compilation happen inside the stage
    monkeypatch.setattr(pipeline, "compile_seconds", lambda: next(clock))
    timings = {"compile_s": 1.0}
    t0 = time.perf_counter() - 4.0  # the stage took 4 s of wall time
    c0 = pipeline.compile_seconds()
    pipeline._stage(timings, "synthesis_s", t0, c0)
    assert 0.4 < timings["synthesis_s"] < 0.7
    assert timings["compile_s"] == 4.5


def test_a_running_compilation_says_so(caplog):
    """A numba compilation that runs for more than half a second is noted on the log while it
    runs, then every few seconds (here the compile events are raised by hand, as numba raises
    them around a compilation), and its time is counted."""
    from numba.core import event
    import dqverify.systems.kernels as kernels
    before = compile_seconds()  # the clock and its watch are running
    with caplog.at_level(logging.INFO, logger="dqverify.systems.kernels"):
        event.start_event("numba:compile", data={})
        time.sleep(kernels.COMPILE_NOTE_S + 0.6)
        assert kernels._CLOCK.compiling_since() is not None
        event.end_event("numba:compile", data={})
    msgs = [r.getMessage() for r in caplog.records]
    # the first compilation of the process says what it is, later ones how long so far
    assert any("compiling numba kernels" in m for m in msgs), msgs
    assert compile_seconds() - before >= kernels.COMPILE_NOTE_S + 0.5
    assert kernels._CLOCK.compiling_since() is None


def test_a_fast_load_says_nothing(caplog):
    import dqverify as dq
    p = dq.load_spec(SPECS / "dcdc_safety.toml")
    symbolic.problem_kernels(p, {})  # warm
    with caplog.at_level(logging.INFO, logger="dqverify"):
        symbolic.problem_kernels(p, {})
        time.sleep(1.0)
    assert not any("compiling" in r.getMessage() for r in caplog.records)


def test_version(capsys):
    import pytest
    import dqverify as dq
    from dqverify.cli import main
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"dqverify {dq.__version__}"


def test_a_silent_stage_says_it_is_still_running(monkeypatch, caplog):
    """A stage that logs nothing for BEAT_S seconds gets a "... still <stage>" line, and the
    progress callback hears the stage start and the beat; a stage that logs often gets none
    (the fault: a beat that ignores the log's own lines would print over them)."""
    import dqverify.progress as progress
    monkeypatch.setattr(progress, "BEAT_S", 0.6)
    heard = []
    with caplog.at_level(logging.INFO, logger="dqverify"):
        with progress.listen(lambda name, s: heard.append((name, s))):
            with progress.stage("testing the beat"):
                progress.note("level 3 of something")
                time.sleep(1.8)
    msgs = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("... still testing the beat (") and m.endswith("; level 3 of something)")
               for m in msgs), msgs
    assert heard[0] == ("testing the beat", 0.0) and any(s > 0 for _, s in heard[1:])
    caplog.clear()
    chatty = logging.getLogger("dqverify.test")
    with caplog.at_level(logging.INFO, logger="dqverify"):
        with progress.stage("a chatty stage"):
            for _ in range(12):
                chatty.info("working")
                time.sleep(0.15)
    assert not any("still a chatty stage" in r.getMessage() for r in caplog.records)


def test_solve_reports_its_stages_to_a_callback():
    import dqverify as dq
    heard = []
    dq.solve(dq.load_spec(SPECS / "dcdc_safety.toml"), max_steps=5,
             progress=lambda name, s: heard.append(name))
    assert "building the abstraction" in heard and "synthesis (safety)" in heard
    assert "simulating the real dynamics" in heard


def test_warm_up_solves_every_kind_of_formula(capsys):
    """dqverify warm-up: a small problem under each formula kind (the fixed points, the
    automaton route, responses), each solved and reported."""
    import dqverify as dq
    from dqverify.api import _WARM_SPEC, WARM_FORMULAS
    from dqverify.cli import main
    for f in WARM_FORMULAS[:1]:  # realizable, so the checks' and simulation's kernels compile
        assert dq.solve(dq.problem_from_toml(_WARM_SPEC.replace("FORMULA", f))).verdict == "holds"
    assert main(["warm-up"]) == 0
    out = capsys.readouterr().out
    for f in WARM_FORMULAS:
        assert f"  {f}: " in out
    assert "later runs load the kernels from the cache" in out


def test_on_a_terminal_the_stages_are_bars(monkeypatch):
    """bars(): each stage draws a tqdm status line (its name, the elapsed time and what it is
    at) on the terminal stream, and no "still" line is printed."""
    import io
    import dqverify.progress as progress
    pytest = __import__("pytest")
    pytest.importorskip("tqdm")
    term = io.StringIO()
    with progress.bars(term):
        with progress.stage("testing the bar"):
            progress.note("level 7")
            time.sleep(1.2)
    text = term.getvalue()
    assert "dqverify: testing the bar 00:0" in text and "level 7" in text
    assert "still" not in text and not progress._bar["on"]


def test_the_watch_does_not_hide_warnings_of_an_unconfigured_application():
    """The progress watch is a handler of the dqverify logger; without any logging set up by
    the application, dqverify's warnings still reach stderr (Python's last resort), and info
    lines do not."""
    import subprocess
    import sys
    code = ("import logging\nfrom dqverify import progress\nwith progress.stage('x'):\n    pass\n"
            "logging.getLogger('dqverify.t').warning('w-line')\n"
            "logging.getLogger('dqverify.t').info('i-line')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "w-line" in r.stderr and "i-line" not in r.stderr
