"""Byte access to a reader's input: a path (memory-mapped) or an in-memory ``bytes`` object.

Readers see one ``Source``: ``buffer`` is the whole content as a read-only buffer that numpy can
view without copying (``np.frombuffer(source.buffer, dtype, count, offset)``), so binary formats
are parsed straight from the page cache and only the selected rows are ever copied.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from models.errors import InvalidInput

#: bytes handed to ``detect_format``
HEAD_BYTES = 4096

SourceLike = str | os.PathLike | bytes | bytearray | memoryview


@dataclass
class Source:
    """One input, opened.

    buffer: the whole content (``mmap`` for files, ``bytes`` otherwise), read-only
    name: file name for extension hints and messages, or None for bare bytes
    path: the file path when the input is a file (libraries such as pye57 need one)
    """

    buffer: bytes | mmap.mmap | memoryview
    name: str | None
    path: Path | None

    @property
    def size(self) -> int:
        """Size of the content in bytes."""
        return len(self.buffer)

    @property
    def head(self) -> bytes:
        """The first ``HEAD_BYTES`` bytes (all of a shorter content), for format detection."""
        return bytes(self.buffer[:HEAD_BYTES])

    def stream(self) -> BinaryIO:
        """A binary file object over the content (for libraries that want one)."""
        if self.path is not None:
            return open(self.path, "rb")
        return io.BytesIO(bytes(self.buffer))


def check_size(size: int, max_bytes: int | None, what: str = "file") -> None:
    """Raise ``too_large`` when ``size`` exceeds ``max_bytes`` (None = no limit)."""
    if max_bytes is not None and size > max_bytes:
        raise InvalidInput(
            f"{what} is {size} bytes, over the limit of {max_bytes} bytes",
            code="too_large",
            details={"size": size, "max_bytes": max_bytes},
        )


@contextlib.contextmanager
def open_source(source: SourceLike, max_bytes: int | None = None) -> Iterator[Source]:
    """Open a path or bytes as a ``Source``; files are memory-mapped, never read whole."""
    if isinstance(source, bytes | bytearray | memoryview):
        data = bytes(source) if not isinstance(source, bytes) else source
        check_size(len(data), max_bytes)
        yield Source(buffer=data, name=None, path=None)
        return
    if not isinstance(source, str | os.PathLike):
        raise InvalidInput(
            f"expected a path or bytes, got {type(source).__name__}",
            code="invalid_option",
        )
    path = Path(source)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InvalidInput(f"cannot open {path.name}: {exc.strerror}", code="unreadable_file") from exc
    if not path.is_file():
        raise InvalidInput(f"{path.name} is not a regular file", code="unreadable_file")
    check_size(size, max_bytes)
    if size == 0:
        yield Source(buffer=b"", name=path.name, path=path)
        return
    try:
        handle = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise InvalidInput(f"cannot open {path.name}: {exc.strerror}", code="unreadable_file") from exc
    try:
        mapped = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError):
        # not mappable (e.g. a pipe or special file): fall back to reading it
        mapped = None
    try:
        if mapped is None:
            yield Source(buffer=handle.read(), name=path.name, path=path)
        else:
            yield Source(buffer=mapped, name=path.name, path=path)
    finally:
        if mapped is not None:
            # numpy views that escaped would make close() fail; the map is then freed by GC
            with contextlib.suppress(BufferError):
                mapped.close()
        handle.close()
