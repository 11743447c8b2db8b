"""Output files: written atomically, byte-for-byte reproducibly, and only where asked.

* :func:`atomic_path` / :func:`write_atomic` write to a temporary file in the target's folder
  and rename it over the target (``os.replace``, atomic on POSIX): an interrupted run leaves
  the previous file or none, never a truncated controller or report.
* :func:`save_npz` writes a ``.npz`` archive with fixed zip timestamps and a fixed entry
  order, so two runs that compute the same arrays write the same bytes (``np.savez`` stamps
  the current time into every entry).
* :func:`safe_name` turns a spec's ``name`` (untrusted text) into one path component: no
  separators, no ``..``, no control or invisible characters, bounded length.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import tempfile
import unicodedata
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["atomic_path", "write_atomic", "save_npz", "safe_name", "reason", "MAX_NAME"]

#: longest output folder name derived from a spec name
MAX_NAME = 80
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]")


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it to ``path``.

    On an exception (KeyboardInterrupt included) the temporary file is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:40]}.", suffix=".tmp", dir=path.parent)
    except OSError as e:  # name the file the caller asked for, not the temporary one
        raise OSError(e.errno, e.strerror, str(path)) from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise



def reason(e: Exception) -> str:
    """Why a file operation failed: the OS's words (``strerror``) when it gives them."""
    return (e.strerror if isinstance(e, OSError) else None) or str(e)

def write_atomic(path, data) -> None:
    """Write ``data`` (str: UTF-8, or bytes) to ``path`` atomically."""
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())


def save_npz(path, arrays: dict, *, compress=True) -> None:
    """``np.savez_compressed`` with reproducible bytes, written atomically.

    Entries are ``name.npy`` in the order of ``arrays``, each stamped 1980-01-01 (the zip
    epoch), in numpy's ``.npy`` format: ``np.load`` reads the archive as any other.
    """
    buf = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(buf, "w", compression=method, allowZip64=True) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            b = io.BytesIO()
            np.lib.format.write_array(b, np.asanyarray(arr), allow_pickle=False)
            zf.writestr(info, b.getvalue())
    write_atomic(path, buf.getvalue())


def safe_name(name: str, default: str = "spec") -> str:
    """One safe path component made from ``name``.

    NFKC-normalised, every character outside ``[A-Za-z0-9._+-]`` (separators, control,
    format and look-alike characters included) replaced by ``_``, leading dots removed
    (no ``.``, ``..`` or hidden folder), at most :data:`MAX_NAME` characters; ``default``
    when nothing is left.
    """
    s = unicodedata.normalize("NFKC", str(name))
    s = _UNSAFE.sub("_", s).lstrip(".")[:MAX_NAME]
    return s if s.strip("_") else default
