"""Entry-point plugins: region choosers and quantizers (groups ``dqverify.choosers``,
``dqverify.quantizers``).

The built-ins are registered in the project's own ``pyproject.toml``, the same path a third
party uses. The table is read lazily (``importlib.metadata``, nothing imported); a plugin
is imported and cached on first use. From a source checkout that is not installed the
built-ins are used directly.
"""

from __future__ import annotations

import importlib
from importlib import metadata

from .errors import InvalidSpec

__all__ = ["available", "load", "BUILTINS"]

BUILTINS = {
    "dqverify.choosers": {"event": "dqverify.regions:EventChooser",
                          "remark1": "dqverify.regions:Remark1Chooser",
                          "uniform": "dqverify.regions:UniformChooser"},
    "dqverify.quantizers": {"uniform": "dqverify.quantizer:UniformQuantizer"},
}
_CACHE = {}


def available(group: str) -> dict:
    """name -> "module:attr" of the plugins of ``group`` (not imported)."""
    found = {ep.name: ep.value for ep in metadata.entry_points(group=group)}
    return found or dict(BUILTINS.get(group, {}))


def load(group: str, name: str):
    """Import (once) and return the plugin ``name`` of ``group``."""
    key = (group, name)
    if key in _CACHE:
        return _CACHE[key]
    table = available(group)
    if name not in table:
        raise InvalidSpec(f"no {group} plugin named {name!r} (installed: "
                          f"{', '.join(sorted(table)) or 'none'})")
    mod, _, attr = table[name].partition(":")
    try:
        obj = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as e:
        raise InvalidSpec(f"the {group} plugin {name!r} ({table[name]}) failed to load: {e}")
    _CACHE[key] = obj
    return obj
