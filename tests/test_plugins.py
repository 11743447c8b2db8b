"""Entry-point plugins: discovery, failure reporting, contracts, the plugins command."""
import importlib.metadata as md
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dqverify import plugins
from dqverify.cli import main
from dqverify.testing import QuantizerContract, boxes, lattices, quantizer_params, small_systems

SPECS = Path(__file__).resolve().parent.parent / "specs"


class TestBuiltinUniformQuantizer(QuantizerContract):
    plugin = "uniform"


def test_plugins_command_lists_builtins_and_external(capsys):
    assert main(["plugins"]) == 0
    out = capsys.readouterr().out
    assert "dqverify.choosers" in out and "event" in out
    assert "unicycle" in out and "dqverify-unicycle" in out
    assert "failed" not in out


def _add_entry_points(monkeypatch, group, entries):
    """Make importlib.metadata report extra entry points (name, value) in ``group``."""
    real = md.entry_points

    def fake(group=None, _g=group):
        eps = list(real(group=group))
        if group == _g:
            eps += [md.EntryPoint(n, v, group) for n, v in entries]
        return eps
    monkeypatch.setattr(md, "entry_points", fake)
    plugins._CACHE.clear()


def test_broken_plugin_is_reported_and_the_rest_works(monkeypatch):
    _add_entry_points(monkeypatch, "dqverify.dynamics",
                      [("broken", "no_such_module_xyz:Thing"),
                       ("nameless", "dqverify.abstractions.regions:Region")])
    st = {i.name: s for i, s in plugins.status() if i.group == "dqverify.dynamics"}
    assert st["broken"].startswith("failed") and "no_such_module_xyz" in st["broken"]
    assert "ModuleNotFoundError" in st["broken"]
    assert st["nameless"].startswith("failed") and "needs 'states'" in st["nameless"]
    assert st["unicycle"] == "ok"
    with pytest.raises(plugins.PluginError, match="broken = no_such_module_xyz"):
        plugins.load("dqverify.dynamics", "broken")
    plugins._CACHE.clear()


def test_no_plugins_env_keeps_only_builtins(monkeypatch):
    monkeypatch.setenv("DQVERIFY_NO_PLUGINS", "1")
    names = {i.name for i in plugins.discover()}
    assert "unicycle" not in names and {"event", "remark1", "uniform"} <= names


def test_spec_with_plugin_dynamics(tmp_path):
    out = tmp_path / "o"
    rc = main(["verify", str(SPECS / "unicycle_reach.toml"), "--out", str(out), "-q"])
    assert rc == 0


@pytest.mark.parametrize("change,key,fragment", [
    (('plugin = "unicycle"', 'plugin = "unicycel"'), "system.plugin", "installed: unicycle"),
    (('k = 1.0', 'speed = 1.0'), "system.parameters.speed", "it has: k"),
    (('plugin = "unicycle"', 'plugin = "unicycle"\nstates = ["a"]'), "system.states",
     "not allowed with system.plugin"),
])
def test_plugin_spec_errors(tmp_path, capsys, change, key, fragment):
    text = (SPECS / "unicycle_reach.toml").read_text().replace(*change)
    spec = tmp_path / "u.toml"
    spec.write_text(text)
    assert main(["verify", str(spec), "-q"]) == 2
    err = capsys.readouterr().err
    assert f"[{key}]" in err and fragment in err


class BrokenDynamics:
    """A deliberately broken dynamics plugin: two expressions for three states."""

    states = ("x", "y", "theta")
    inputs = ("v",)
    parameters = {}

    def rhs(self, x, u, p):
        return [u[0], u[0]]


def test_conformance_kit_fails_a_broken_plugin_with_a_useful_message(monkeypatch):
    from dqverify.testing import DynamicsContract
    _add_entry_points(monkeypatch, "dqverify.dynamics",
                      [("brokendyn", "test_plugins:BrokenDynamics")])

    class TestBroken(DynamicsContract):
        plugin = "brokendyn"
    case = TestBroken()
    case.test_loads_and_declares_names()  # the names are fine
    with pytest.raises(Exception, match="f must be a column of 3 expressions"):
        case.test_rhs_shape_and_symbols()
    plugins._CACHE.clear()


def test_pytest_option_runs_the_conformance_module(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "--dqverify-conformance",
                        "-p", "no:cacheprovider"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "passed" in r.stdout and "test_dynamics_plugin" not in r.stdout  # quiet, all passed


@given(small_systems(), st.integers(0, 2 ** 31))
@settings(max_examples=15, deadline=None)
def test_strategy_small_systems_compile_like_casadi(system, seed):
    """dqverify.testing.small_systems: kernels generated for it agree with casadi."""
    from dqverify.systems.kernels import compile_kernels
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2, 2, (16, system.n))
    U = rng.uniform(-1, 1, (16, system.m))
    assert np.allclose(compile_kernels(system).rhs(X, U), system.evaluate(X, U), atol=1e-12)


@given(lattices(), boxes(n=None), quantizer_params())
@settings(max_examples=40, deadline=None)
def test_strategies_boxes_lattices_quantizers(g, box, qp):
    """The other strategies draw valid objects: lattices locate their own points, boxes are
    proper, quantizer parameters make quantizers that pass conditions (i)-(iii)."""
    from dqverify.abstractions.quantizer import UniformQuantizer, check_conditions
    assert np.all(g.locate(g.centres()) == np.arange(g.size))
    lo, hi = box
    assert np.all(lo < hi)
    check_conditions(UniformQuantizer(*qp))
