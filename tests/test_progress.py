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
    assert any(m.startswith("compiling numba kernels") for m in msgs), msgs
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
