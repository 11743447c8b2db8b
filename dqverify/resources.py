"""Resource guard: estimate the memory a run needs *before* allocating, refuse with the estimate.

A spec file is untrusted input (``docs/security.md``): an ``eta`` of 4·10⁻⁷ on the DC-DC box
asks for 10¹² cells. Every stage that allocates arrays proportional to the number of
(cell, input) pairs is preceded by :func:`check_memory`, which raises
:class:`~dqverify.errors.ResourceLimit` (exit 2) with the estimate, the sizes it comes from
and the limit, in well under a second.

The limit is ``--max-memory SIZE`` (``Problem.max_memory``), by default
:data:`DEFAULT_FRACTION` of the memory available when the run starts.

The estimates count the arrays the pipeline keeps (successor boxes, the predecessor index,
the fixed-point arrays of the synthesis, the controller tables); they are meant to be within
a small factor of the peak, never an exact figure.
"""

from __future__ import annotations

import math
import os
import re
import resource
import sys

from .errors import InvalidSpec, ResourceLimit

__all__ = ["parse_size", "format_bytes", "available_memory", "memory_limit",
           "pairs_estimate", "peak_memory", "resident_memory", "describe_pairs", "LIBRARY_BASELINE",
           "check_memory", "DEFAULT_FRACTION", "parse_scheduler"]

#: default limit as a fraction of the available memory
DEFAULT_FRACTION = 0.8

_UNITS = {"": 1, "B": 1, "K": 1e3, "KB": 1e3, "M": 1e6, "MB": 1e6, "G": 1e9, "GB": 1e9,
          "T": 1e12, "TB": 1e12, "KIB": 1024.0, "MIB": 1024.0 ** 2, "GIB": 1024.0 ** 3,
          "TIB": 1024.0 ** 4}
_SIZE = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*$")


def parse_size(text) -> int:
    """Bytes of a size such as ``"1.5GB"``, ``"800 MiB"``, ``"2e9"`` (decimal units by default).

    Raises :class:`InvalidSpec` (with key ``--max-memory``-style context left to the
    caller) for anything else.
    """
    if isinstance(text, bool):
        raise InvalidSpec(f"expected a size such as '1.5GB' or '800MiB', got {text!r}")
    if isinstance(text, (int, float)):
        value, unit = float(text), ""
    else:
        m = _SIZE.match(str(text))
        if not m or m.group(2).upper() not in _UNITS:
            raise InvalidSpec(f"expected a size such as '1.5GB' or '800MiB', got {str(text)[:40]!r}")
        value, unit = float(m.group(1)), m.group(2).upper()
    b = value * _UNITS[unit]
    if not (math.isfinite(b) and b > 0):
        raise InvalidSpec(f"expected a positive size, got {str(text)[:40]!r}")
    return int(b)


def format_bytes(b: float) -> str:
    """``9.3 TB``, ``19 GB``, ``512 MB`` (decimal units, 2 significant digits)."""
    for unit, f in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= f:
            v = b / f
            return f"{v:.2g} {unit}" if v < 10 else f"{v:.0f} {unit}"
    return f"{int(b)} B"


def available_memory() -> int:
    """Memory available to this run (``MemAvailable`` on Linux, else free physical pages)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


class MemoryLimit(int):
    """A memory limit in bytes that remembers where it was set (``--max-memory`` or the spec's
    ``[execution] max_memory``), so that a refusal names the right knob."""

    source: str = "--max-memory"

    def __new__(cls, value, source="--max-memory"):
        obj = super().__new__(cls, int(value))
        obj.source = source
        return obj


def memory_limit(max_memory=None) -> tuple[int, str]:
    """(limit in bytes, where it comes from)."""
    if max_memory is not None:
        return int(max_memory), getattr(max_memory, "source", "--max-memory")
    return int(DEFAULT_FRACTION * available_memory()), \
        f"{DEFAULT_FRACTION:.0%} of the available memory; raise it with --max-memory"


#: resident memory of the process before any array of the problem: the interpreter, numpy,
#: casadi, numba (with the compiled kernels) and networkx, as measured by
#: benchmarks/memory_guard.py on the smallest specs (189-208 MB peak here, 259-296 MB in a fresh
#: CI environment with the same package versions)
LIBRARY_BASELINE = 280 * 2 ** 20


def peak_memory() -> int:
    """Peak resident bytes of this process: the high-water mark of its address space (Linux
    ``VmHWM``), else ``ru_maxrss``. ``ru_maxrss`` survives ``exec``: a dqverify started by a
    large process (a pytest worker of 780 MB) reported that parent's size as its own peak,
    whatever it solved; ``VmHWM`` starts anew with the program."""
    hwm = _status_bytes("VmHWM")
    if hwm is not None:
        return hwm
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r if sys.platform == "darwin" else r * 1024


def resident_memory() -> int | None:
    """Bytes resident in this process now (Linux ``VmRSS``); None where it cannot be read."""
    return _status_bytes("VmRSS")


def _status_bytes(field: str) -> int | None:
    """A memory line of ``/proc/self/status`` (in kB there) in bytes; None where it cannot be
    read (not Linux)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def pairs_estimate(cells: int, inputs: int, n: int, index_bytes: int = 2,
                   memory_states: int = 1) -> int:
    """Bytes kept for ``cells`` × ``inputs`` pairs of an abstraction of dimension ``n``.

    Per pair: the successor box (2·n coordinates), the predecessor index (an int32 pair id
    and n box widths), the synthesis counters and flags (int32 + 2 bools per memory state)
    and the controller's permissive table (1 bit, counted as a byte). Per cell: the value,
    choice and queue arrays (int32/int32/int64) and the labels, per memory state.
    """
    P = cells * inputs
    per_pair = 3 * n * index_bytes + 4 + memory_states * 6 + 1
    per_cell = memory_states * 24 + 16
    return P * per_pair + cells * per_cell


def _sci(x: int) -> str:
    """``1,234,567`` below 10⁷, else ``2.3·10^12``."""
    if x < 10 ** 7:
        return f"{x:,}"
    e = len(str(int(x))) - 1
    mant = x / 10 ** e
    return (f"{mant:.2g}·10^{e}" if round(mant, 1) != 1 else f"10^{e}")


def check_memory(needed: int, what: str, max_memory=None, *, file=None,
                 key="state_space.eta") -> None:
    """Refuse (:class:`ResourceLimit`) when ``needed`` bytes exceed the limit."""
    limit, source = memory_limit(max_memory)
    if needed > limit:
        raise ResourceLimit(f"needs about {format_bytes(needed)} for {what}; limit "
                            f"{format_bytes(limit)} ({source})", file=file, key=key)


def describe_pairs(cells: int, inputs: int) -> str:
    """``10^12 cells × 2 inputs`` (for the guard's messages)."""
    return f"{_sci(cells)} cells × {_sci(inputs)} inputs"


_LOCAL = re.compile(r"local(?::([0-9]{1,4}))?")
_TCP = re.compile(r"(tcp|tls|inproc)://[A-Za-z0-9_.\-\[\]:]+")

#: workers of ``--scheduler local`` without a count
DEFAULT_LOCAL_WORKERS = 2


def parse_scheduler(text, file=None, key="execution.scheduler"):
    """``"local"``, ``"local:N"`` or ``"tcp://HOST:PORT"`` -> ("local", N) or ("address", text);
    anything else is bad input (exit 2) naming ``key``."""
    if not isinstance(text, str):
        raise InvalidSpec(f"expected a string such as \"local:2\" or \"tcp://HOST:PORT\", got "
                          f"{type(text).__name__}", file=file, key=key)
    s = text.strip()
    m = _LOCAL.fullmatch(s)
    if m:
        n = DEFAULT_LOCAL_WORKERS if m.group(1) is None else int(m.group(1))
        if not 1 <= n <= 256:
            raise InvalidSpec(f"expected between 1 and 256 local workers, got {n}", file=file,
                              key=key)
        return ("local", n)
    if _TCP.fullmatch(s):
        return ("address", s)
    raise InvalidSpec(f"expected \"local\", \"local:N\" (N workers on this machine) or the "
                      f"address of a running dask scheduler (\"tcp://HOST:PORT\"), got "
                      f"{text[:80]!r}", file=file, key=key)
