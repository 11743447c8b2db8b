"""The package's layering (docs/architecture.md, "Layers"): the import graph of dqverify's own
modules, function-level imports included, has no cycle and no edge from a lower layer to a
higher one; a function-level import of the package's own modules says why it is deferred.

The graph is read from the source with ``ast`` (nothing is imported), so moving an import into a
function does not hide it.
"""

import ast
from pathlib import Path

import networkx as nx
import pytest

PKG = Path(__file__).resolve().parent.parent / "dqverify"

#: lowest first: a module may import its own layer's modules (without cycles) and lower layers
LAYERS = [
    ("ground", ["dqverify.errors", "dqverify.resources", "dqverify.plugins", "dqverify.io.files",
                "dqverify.recheck",
                "dqverify.progress"]),
    ("systems", ["dqverify.systems"]),
    ("abstractions", ["dqverify.abstractions"]),
    ("games", ["dqverify.games"]),
    ("checks", ["dqverify.checks"]),
    ("symbolic", ["dqverify.symbolic"]),
    ("stability", ["dqverify.stability"]),
    ("problem", ["dqverify.problem"]),
    ("io", ["dqverify.io"]),
    ("solution", ["dqverify.solution"]),
    ("distributed", ["dqverify.distributed"]),
    ("pipeline", ["dqverify.pipeline"]),
    ("api", ["dqverify.api", "dqverify.explain"]),
    ("front", ["dqverify.cli", "dqverify.testing", "dqverify.fuzz", "dqverify.pytest_plugin",
               "dqverify._conformance", "dqverify.__main__", "dqverify"]),
]

#: the comment a function-level import of the package's own modules carries
DEFERRED = "# deferred:"


def _modules():
    out = {}
    for f in sorted(PKG.rglob("*.py")):
        parts = list(f.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


MODULES = _modules()


def layer_of(mod: str) -> int:
    best, idx = "", None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (mod == p or mod.startswith(p + ".")) and len(p) > len(best):
                best, idx = p, i
    assert idx is not None, f"{mod} is in no layer of tests/test_layers.py"
    return idx


def _target(mod, node, is_pkg, name=None):
    if isinstance(node, ast.Import):
        t = name
    else:
        if node.level:
            base = mod.split(".") if is_pkg else mod.split(".")[:-1]
            base = base[:len(base) - node.level + 1]
            t = ".".join(base + ([node.module] if node.module else []))
        else:
            t = node.module or ""
        if name is not None and f"{t}.{name}" in MODULES:
            t = f"{t}.{name}"
    if not (t == "dqverify" or t.startswith("dqverify.")):
        return None
    while t not in MODULES and "." in t:
        t = t.rsplit(".", 1)[0]
    return t


def _edges_of(mod, src, is_pkg):
    """(importer, imported, line, in a function, source line) for every import statement of
    the package's own modules in the source ``src`` of module ``mod``."""
    out = []
    lines = src.splitlines()

    def visit(node, in_fn):
        for child in ast.iter_child_nodes(node):
            fn = in_fn or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for a in child.names:
                    t = _target(mod, child, is_pkg, a.name)
                    if t is not None and t != mod:
                        out.append((mod, t, child.lineno, in_fn, lines[child.lineno - 1]))
            visit(child, fn)
    visit(ast.parse(src), False)
    return out


def _edges():
    out = []
    for mod, f in MODULES.items():
        out += _edges_of(mod, f.read_text(), f.name == "__init__.py")
    return out


EDGES = _edges()


def test_every_module_has_a_layer():
    for mod in MODULES:
        layer_of(mod)


def test_no_import_cycle():
    g = nx.DiGraph()
    g.add_nodes_from(MODULES)
    g.add_edges_from((a, b) for a, b, *_ in EDGES)
    cycles = [sorted(c) for c in nx.strongly_connected_components(g) if len(c) > 1]
    assert not cycles, f"import cycles (function-level imports count): {cycles}"


def test_no_upward_import():
    bad = [f"{a}:{line} imports {b} ({LAYERS[layer_of(a)][0]} -> {LAYERS[layer_of(b)][0]})"
           for a, b, line, *_ in EDGES if layer_of(b) > layer_of(a)]
    assert not bad, "imports from a lower layer to a higher one:\n" + "\n".join(bad)


def test_function_level_imports_say_why():
    bad = [f"{a}:{line}: {text.strip()}" for a, b, line, in_fn, text in EDGES
           if in_fn and DEFERRED not in text]
    assert not bad, (f"function-level imports of the package's own modules without a "
                     f"'{DEFERRED} <reason>' comment (move them to the top of the module, or "
                     f"say why they wait):\n" + "\n".join(bad))


@pytest.mark.parametrize("src,expect", [
    ("def f():\n    from .pipeline import solve\n", [("dqverify.pipeline", True)]),
    ("import dqverify.api as a\n", [("dqverify.api", False)]),
    ("from . import api\n", [("dqverify.api", False)]),
    ("class C:\n    def m(self):\n        from .io.spec import load_spec\n",
     [("dqverify.io.spec", True)]),
    ("import numpy as np\n", []),
])
def test_the_walker_sees_every_import_form(src, expect):
    """The walker itself, on sources it did not read: function-level imports are edges (and
    marked so), and so are both import forms; other packages are not."""
    got = [(t, in_fn) for _, t, _, in_fn, _ in _edges_of("dqverify.cli", src, False)]
    assert got == expect


def test_an_upward_import_and_a_cycle_would_be_caught():
    """The checks fire: an import of the pipeline from games (upward) and a function-level
    import closing a cycle are reported."""
    up = _edges_of("dqverify.games.formula", "def f():\n    from ..pipeline import solve\n",
                   False)
    assert [(a, b) for a, b, *_ in up if layer_of(b) > layer_of(a)] == \
        [("dqverify.games.formula", "dqverify.pipeline")]
    # systems.expr imports errors; errors importing systems.expr inside a function closes a cycle
    assert ("dqverify.systems.expr", "dqverify.errors") in {(a, b) for a, b, *_ in EDGES}
    g = nx.DiGraph()
    g.add_edges_from((a, b) for a, b, *_ in EDGES)
    back = _edges_of("dqverify.errors", "def f():\n    from .systems import expr\n", False)
    assert [(a, b, fn) for a, b, _, fn, _ in back] == \
        [("dqverify.errors", "dqverify.systems.expr", True)]
    g.add_edges_from((a, b) for a, b, *_ in back)
    cycles = [c for c in nx.strongly_connected_components(g) if len(c) > 1]
    assert cycles == [{"dqverify.errors", "dqverify.systems.expr"}]
