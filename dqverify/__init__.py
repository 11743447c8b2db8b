"""dqverify: symbolic abstractions with dynamic quantization, and correct-by-construction
controllers, checked again independently and on the real dynamics.

The public API (``docs/api.md``) is this flat namespace; the subpackages follow the data flow:

``dqverify.systems``
    the control system and its compiled forms: the safe expression language, casadi systems,
    code generation, numba kernels, interval arithmetic, growth bounds;
``dqverify.abstractions``
    grids, sets, the uniform abstraction, quantizers, regions, guide paths, the dynamic
    (region-based) model, explicit models;
``dqverify.games``
    formulas, fixed points, monitors, synthesis, controllers;
``dqverify.checks``
    the certificate check, closed-loop model checking, simulation of the real dynamics;
``dqverify.stability``
    δ-GAS certificates and Theorems 1–2;
``dqverify.io``
    spec files, reports, graph export, plots, output files;

and ``dqverify.pipeline`` only orchestrates them. Names are imported on first use, so
``import dqverify`` is cheap.
"""

from __future__ import annotations

import importlib

__version__ = "0.2.0"

_EXPORTS = {
    "load_spec": ("dqverify.io.spec", "load_spec"),
    "Problem": ("dqverify.problem", "Problem"),
    "problem_from_toml": ("dqverify.api", "problem_from_toml"),
    "build_problem": ("dqverify.api", "build_problem"),
    "system_from_casadi": ("dqverify.api", "system_from_casadi"),
    "solve": ("dqverify.api", "solve"),
    "compress": ("dqverify.api", "compress"),
    "conditions": ("dqverify.api", "conditions"),
    "Controller": ("dqverify.games.controller", "Controller"),
    "ControlSystem": ("dqverify.systems.control", "ControlSystem"),
    "Solution": ("dqverify.solution", "Solution"),
    "DynamicSolution": ("dqverify.solution", "DynamicSolution"),
    "Trajectory": ("dqverify.checks.simulate", "Trajectory"),
    "parse_formula": ("dqverify.games.formula", "parse_formula"),
    "parse_expression": ("dqverify.systems.expr", "parse_expression"),
    "UniformGrid": ("dqverify.abstractions.grid", "UniformGrid"),
    "DQVerifyError": ("dqverify.errors", "DQVerifyError"),
    "InvalidSpec": ("dqverify.errors", "InvalidSpec"),
    "ResourceLimit": ("dqverify.errors", "ResourceLimit"),
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name):
    try:
        module, attr = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'dqverify' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__():
    return __all__
