"""Atomic file replacement: write to a temporary sibling, then ``os.replace`` it into place.

An interrupted or failing writer therefore never leaves a half-written output file, and an
existing file of the same name stays intact until the new one is complete.
"""
from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

__all__ = ["atomic_path", "temporary_name"]


def temporary_name(final: Path) -> Path:
    """Temporary sibling of ``final``: ``.<name>.<pid>.tmp<suffix>`` in the same folder.

    The final suffix is kept at the end so tools that choose a format by extension still work,
    and the same folder guarantees ``os.replace`` is an atomic rename on one file system.
    """
    final = Path(final)
    return final.with_name(f".{final.name}.{os.getpid()}.tmp{final.suffix}")


@contextlib.contextmanager
def atomic_path(final: Path | str) -> Iterator[Path]:
    """Yield a temporary path to write to; move it onto ``final`` when the block succeeds.

    On an exception inside the block the temporary file (if any) is removed, ``final`` is left
    untouched and the exception propagates. A block that finishes without creating the
    temporary file is an error (``FileNotFoundError`` from ``os.replace``).
    """
    final = Path(final)
    tmp = temporary_name(final)
    try:
        yield tmp
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
