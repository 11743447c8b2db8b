"""Entry-point plugins: dynamics, quantizers and region choosers.

Groups (names must be identifiers):

``dqverify.dynamics``
    an object (class or instance) with ``states`` and ``inputs`` (tuples of names),
    ``parameters`` (dict of default values) and ``rhs(x, u, p) -> casadi SX`` (x, u: SX
    columns; p: dict of floats) — see :class:`DynamicsPlugin`;
``dqverify.quantizers``
    a class ``Q(step, M, **params)`` whose instances satisfy
    :class:`dqverify.abstractions.quantizer.Quantizer` and conditions (i)–(iii);
``dqverify.choosers``
    a class with ``from_spec(problem)`` returning an object with
    ``choose(path, obstacles, safe_sets) -> list[Region]``.

Discovery is lazy: :func:`discover` reads the entry-point table without importing
anything; :func:`load` imports a plugin once, checks its contract, caches it, and raises
:class:`PluginError` naming the distribution, version and entry point when it fails —
the other plugins keep working. ``DQVERIFY_NO_PLUGINS=1`` keeps only dqverify's own
entries. The built-ins are registered in the project's own ``pyproject.toml``, the same
path a third party uses; from a source checkout that is not installed they are used
directly.
"""

from __future__ import annotations

import importlib
import os
import re
from dataclasses import dataclass
from importlib import metadata
from typing import Protocol, runtime_checkable

from .errors import InvalidSpec

__all__ = ["GROUPS", "PluginInfo", "PluginError", "DynamicsPlugin", "discover", "available",
           "load", "status", "BUILTINS"]

GROUPS = ("dqverify.dynamics", "dqverify.quantizers", "dqverify.choosers")
BUILTINS = {
    "dqverify.dynamics": {},
    "dqverify.choosers": {"event": "dqverify.abstractions.regions:EventChooser",
                          "remark1": "dqverify.abstractions.regions:Remark1Chooser",
                          "uniform": "dqverify.abstractions.regions:UniformChooser"},
    "dqverify.quantizers": {"uniform": "dqverify.abstractions.quantizer:UniformQuantizer"},
}
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z_0-9]*$")
_CACHE: dict = {}


class PluginError(InvalidSpec):
    """A plugin failed to import or breaks its contract."""


@runtime_checkable
class DynamicsPlugin(Protocol):
    """The contract of a ``dqverify.dynamics`` plugin."""

    states: tuple
    inputs: tuple
    parameters: dict

    def rhs(self, x, u, p): ...


@dataclass(frozen=True)
class PluginInfo:
    group: str
    name: str
    value: str  # "module:attr"
    distribution: str
    version: str

    def describe(self) -> str:
        return f"{self.group}:{self.name} = {self.value} ({self.distribution} {self.version})"


def discover(group: str | None = None) -> list:
    """All entry points of the plugin groups (nothing is imported)."""
    out = []
    no_third = os.environ.get("DQVERIFY_NO_PLUGINS", "") not in ("", "0")
    for g in ([group] if group else GROUPS):
        found = []
        for ep in metadata.entry_points(group=g):
            dist = getattr(ep, "dist", None)
            dname = dist.metadata["Name"] if dist is not None else "?"
            dver = dist.version if dist is not None else "?"
            if no_third and dname != "dqverify":
                continue
            found.append(PluginInfo(g, ep.name, ep.value, dname, dver))
        if not any(p.distribution == "dqverify" for p in found):  # source checkout
            found += [PluginInfo(g, n, v, "dqverify", "(source)")
                      for n, v in BUILTINS.get(g, {}).items()
                      if n not in {p.name for p in found}]
        out += found
    return out


def available(group: str) -> dict:
    """name -> "module:attr" of the plugins of ``group`` (not imported)."""
    return {p.name: p.value for p in discover(group)}


def _validate(info: PluginInfo, obj):
    if not _IDENT.match(info.name):
        raise PluginError(f"plugin name {info.name!r} is not an identifier ({info.describe()})")
    g = info.group
    if g == "dqverify.dynamics":
        for attr in ("states", "inputs", "parameters", "rhs"):
            if not hasattr(obj, attr):
                raise PluginError(f"{info.describe()}: a dynamics plugin needs {attr!r}")
        try:
            inst = obj() if isinstance(obj, type) else obj
        except Exception as e:
            raise PluginError(f"{info.describe()}: a dynamics plugin class must be "
                              f"constructible without arguments ({type(e).__name__}: {e})")
        names = list(inst.states) + list(inst.inputs) + list(inst.parameters)
        if not names or not all(isinstance(s, str) and _IDENT.match(s) for s in names):
            raise PluginError(f"{info.describe()}: states, inputs and parameters must be "
                              "identifiers")
        if len(set(names)) != len(names):
            raise PluginError(f"{info.describe()}: duplicate names among states, inputs and "
                              "parameters")
        return inst
    if g == "dqverify.choosers":
        if not hasattr(obj, "from_spec"):
            raise PluginError(f"{info.describe()}: a chooser needs a from_spec(problem) "
                              "class method")
        return obj
    if g == "dqverify.quantizers":
        if not callable(obj):
            raise PluginError(f"{info.describe()}: a quantizer plugin must be a class")
        return obj
    return obj


#: plugins that live in dqverify's own repository (plugins/), by group and name
KNOWN = {
    ("dqverify.dynamics", "unicycle"): "dqverify-unicycle",
    ("dqverify.choosers", "growth"): "dqverify-growth-chooser",
    ("dqverify.quantizers", "log"): "dqverify-logquantizer",
}


def missing_message(group: str, name, installed) -> str:
    """"no such plugin", with the package that provides it and the pip command when known."""
    shown = repr(name) if isinstance(name, str) and len(name) < 60 else "given"
    msg = (f"no {group} plugin named {shown} (installed: "
           f"{', '.join(sorted(installed)) or 'none'})")
    pkg = KNOWN.get((group, name)) if isinstance(name, str) else None
    if pkg:
        msg += (f"; it is provided by the package {pkg} in dqverify's plugins/ folder: "
                f"pip install ./plugins/{pkg} (from a dqverify checkout)")
    return msg


def load(group: str, name: str):
    """Import (once), check the contract of, and return the plugin ``name`` of ``group``."""
    key = (group, name if isinstance(name, str) else repr(name))
    if key in _CACHE:
        return _CACHE[key]
    infos = {p.name: p for p in discover(group)}
    if not isinstance(name, str) or name not in infos:
        raise InvalidSpec(missing_message(group, name, infos))
    info = infos[name]
    mod, _, attr = info.value.partition(":")
    try:
        obj = importlib.import_module(mod)
        for part in attr.split(".") if attr else []:
            obj = getattr(obj, part)
    except Exception as e:  # a broken plugin must not take the rest down
        raise PluginError(f"{info.describe()} failed to load: {type(e).__name__}: {e}") from None
    obj = _validate(info, obj)
    _CACHE[key] = obj
    return obj


def status() -> list:
    """(PluginInfo, "ok" | "failed: why") for every discovered plugin."""
    out = []
    for info in discover():
        try:
            load(info.group, info.name)
            out.append((info, "ok"))
        except (PluginError, InvalidSpec) as e:
            out.append((info, f"failed: {e}"))
    return out
