"""Reading input files with a size limit; writing output files: never half written."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path: str | os.PathLike, text: str | bytes) -> None:
    """Write ``text`` (UTF-8) or bytes to ``path`` through a temporary file beside it and a
    rename.

    A reader sees the old file or the whole new one, never a part; on any error the
    temporary file is removed and ``path`` is left as it was. The file gets the usual
    permissions (0666 less the umask), not the temporary file's private 0600.
    """
    path = Path(path)
    check_writable(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(text if isinstance(text, bytes) else text.encode("utf-8"))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable(path: str | os.PathLike) -> None:
    """Raise a one-line ``OSError`` naming ``path`` unless a file can be written there."""
    parent = Path(path).parent
    if not parent.is_dir():
        raise OSError(f"{path}: cannot write: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OSError(f"{path}: cannot write: directory {str(parent)!r} is not writable")


def read_limited(path: str | os.PathLike, limit: int) -> bytes:
    """The bytes of the file at ``path``; an ``OSError`` when it holds more than ``limit``.

    At most ``limit + 1`` bytes are read, so an endless file (``/dev/zero``, a FIFO that
    never closes its writer) cannot exhaust memory.
    """
    with open(path, "rb") as handle:
        data = handle.read(limit + 1)
    if len(data) > limit:
        raise OSError(f"larger than the limit of {limit / 2**20:g} MiB for this kind of file")
    return data
