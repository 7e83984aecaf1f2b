"""Files read once: within a command's start-up, an input file is read from disk one time.

A command runs inside :func:`read_once` (``hgs_runtime.cli.main`` does it for every command); in
there :func:`file_bytes` reads a file the first time it is asked for and hands the same bytes to
every later caller while the file is unchanged (same size and modification time; a changed file
is read again). So a config, a preset, a unit profile, a DBC or a course is read once however many
parts of the start-up look at it, and they all see one version of it. Outside :func:`read_once`,
every call reads the file.
"""

from __future__ import annotations

from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Iterator

# resolved path -> ((size, mtime_ns), bytes) of the files read in the current read_once block
_READ: ContextVar[dict[str, tuple[tuple[int, int], bytes]] | None] = ContextVar("hgs_files_read", default=None)


@contextmanager
def read_once() -> Iterator[None]:
    """A block within which each unchanged file is read from disk once."""
    token = _READ.set({})
    try:
        yield
    finally:
        _READ.reset(token)


def file_bytes(path: str | Path) -> bytes:
    """The bytes of ``path`` (raises what :meth:`Path.read_bytes` raises)."""
    path = Path(path)
    read = _READ.get()
    if read is None:
        return path.read_bytes()
    stat = path.stat()
    version = (stat.st_size, stat.st_mtime_ns)
    key = str(path.resolve())
    known = read.get(key)
    if known is not None and known[0] == version:
        return known[1]
    data = path.read_bytes()
    read[key] = (version, data)
    return data


def file_text(path: str | Path, errors: str = "strict") -> str:
    r"""The text of ``path``, UTF-8 with newlines as ``Path.read_text`` gives them (``\r\n`` and
    ``\r`` read as ``\n``); ``errors`` as for :meth:`bytes.decode`."""
    return file_bytes(path).decode("utf-8", errors).replace("\r\n", "\n").replace("\r", "\n")
