"""Reading input files with a size limit; writing output files: never half written."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path


def write_atomic(path: str | os.PathLike, text: str | bytes | Iterable[bytes]) -> None:
    """Write ``text`` (UTF-8), bytes or an iterable of bytes chunks (written as they come,
    so that the whole never needs to be in memory) to ``path`` through a temporary file
    beside it and a rename.

    A reader sees the old file or the whole new one, never a part; on any error the
    temporary file is removed and ``path`` is left as it was. The file gets the usual
    permissions (0666 less the umask), not the temporary file's private 0600.
    """
    check_writable(path)
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            if isinstance(text, str):
                handle.write(text.encode("utf-8"))
            elif isinstance(text, bytes):
                handle.write(text)
            else:
                handle.writelines(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        check_writable(path)  # again: something may have appeared there meanwhile
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable(path: str | os.PathLike) -> None:
    """Raise a one-line ``OSError`` naming ``path`` unless a regular file can be written there.

    tigrid writes only regular files, by rename: an existing path that is a symbolic link
    (to anything), a directory, a device (``/dev/null`` included), a FIFO or a socket is
    refused, never replaced or written through; so are an empty path and a missing or
    read-only directory.
    """
    if not os.fspath(path):
        raise OSError("cannot write: the output path is empty")
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise OSError(f"{path}: cannot write: {exc.strerror}") from None
    if mode is not None and not stat.S_ISREG(mode):
        raise OSError(f"{path}: cannot write: it exists and is {_kind(mode)}; tigrid writes "
                      f"only regular files and never replaces anything else")
    parent = Path(path).parent
    if not parent.is_dir():
        raise OSError(f"{path}: cannot write: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OSError(f"{path}: cannot write: directory {str(parent)!r} is not writable")


def read_text(path: str | os.PathLike, limit: int, what: str) -> str:
    """The UTF-8 text of the input file at ``path`` (:func:`read_bytes`, :func:`utf8`).

    Raises
    ------
    ValueError
        One line without the file name (the caller's error class adds it): the file cannot
        be read as ``what`` (missing, not a regular file, over ``limit`` bytes) or is not
        UTF-8.
    """
    return utf8(read_bytes(path, limit, what))


def read_bytes(path: str | os.PathLike, limit: int, what: str) -> bytes:
    """The bytes of the input file at ``path`` (:func:`read_limited`); a one-line
    ``ValueError`` without the file name when it cannot be read as ``what``."""
    try:
        return read_limited(path, limit)
    except OSError as exc:
        raise ValueError(f"cannot read {what}: {exc.strerror or exc}") from None


def utf8(data: bytes) -> str:
    """``data`` decoded as UTF-8; a one-line ``ValueError`` where it is not."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def read_limited(path: str | os.PathLike, limit: int) -> bytes:
    """The bytes of the file at ``path``; an ``OSError`` when it holds more than ``limit``.

    Only a regular file (or a link to one) is read: a FIFO would block until a writer
    comes, and a device such as ``/dev/zero`` never ends. At most ``limit + 1`` bytes are
    read, so a file that grows while it is read cannot exhaust memory either.
    """
    mode = os.stat(path).st_mode
    if not stat.S_ISREG(mode):
        raise OSError(f"not a regular file ({_kind(mode)})")
    too_large = OSError(f"larger than the limit of {limit / 2**20:g} MiB for this kind of "
                        f"file")
    with open(path, "rb") as handle:
        size = os.fstat(handle.fileno()).st_size
        if size > limit:
            raise too_large
        # read(n) reserves n bytes first: ask for the size (and one more, to see the file
        # grow), then for whatever it grew by, never for the whole limit at once.
        data = handle.read(size + 1)
        while len(data) <= limit:
            more = handle.read(min(_CHUNK, limit + 1 - len(data)))
            if not more:
                break
            data += more
    if len(data) > limit:
        raise too_large
    return data


# Bytes read at a time from a file that grows while it is read.
_CHUNK = 1 << 24


def check_output_dir(path: str | os.PathLike, names: tuple[str, ...]) -> None:
    """Raise a one-line ``OSError`` unless the files ``names`` can be written in directory
    ``path`` (which may not exist yet: its nearest existing ancestor must be writable)."""
    if not os.fspath(path):
        raise OSError("cannot write: the output directory is empty")
    folder = Path(path)
    if os.path.lexists(folder) and not folder.is_dir():
        raise OSError(f"{folder}: cannot write: it exists and is not a directory")
    if folder.is_dir():
        for name in names:
            check_writable(folder / name)
        return
    ancestor = folder.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not (ancestor.is_dir() and os.access(ancestor, os.W_OK | os.X_OK)):
        raise OSError(f"{folder}: cannot create: {str(ancestor)!r} is not a writable "
                      f"directory")


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"
