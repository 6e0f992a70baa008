"""CSV tables (e.g. ``cube_summary.csv``), written atomically with full float precision.

Floats are written with ``repr`` (shortest round-tripping decimal, e.g. ``0.6037299414518334``)
so ``float(text) == value`` exactly when the table is read back.
"""
from __future__ import annotations

import csv
import io
import numbers
from collections.abc import Iterable, Sequence
from pathlib import Path

from mpmx.output.atomic import atomic_path

__all__ = ["append_csv_row", "write_csv", "write_array_csv", "format_value", "read_csv_header"]

Value = float | int | str


def format_value(value: Value) -> str:
    """Text of one table cell: ``repr`` of a float (full precision), ``str`` otherwise.

    numpy scalars are accepted (``np.float64`` -> Python float, ``np.int64`` -> int).
    """
    if isinstance(value, (bool, str)):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    return str(value)


def _format_rows(header: Sequence[str] | None, rows: Iterable[Sequence[Value]], ncol: int) -> str:
    """CSV text (``\\n`` line ends) for an optional header line followed by ``rows``."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    if header is not None:
        writer.writerow([str(h) for h in header])
    for row in rows:
        row = list(row)
        if len(row) != ncol:
            raise ValueError(f"row has {len(row)} values but the header has {ncol} columns: {row!r}")
        writer.writerow([format_value(v) for v in row])
    return buffer.getvalue()


def read_csv_header(path: Path | str) -> list[str] | None:
    """Column names on the first line of ``path``; ``None`` if the file is missing or empty."""
    path = Path(path)
    if not path.exists():
        return None
    with open(path, newline="") as f:
        first = f.readline()
    if not first.strip():
        return None
    return next(csv.reader([first]))


def write_csv(path: Path | str, header: Sequence[str], rows: Iterable[Sequence[Value]]) -> None:
    """Write a whole table (header + ``rows``, each of ``len(header)`` values) atomically."""
    path = Path(path)
    text = _format_rows(header, rows, len(header))
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            f.write(text)


def write_array_csv(path: Path | str, header: Sequence[str], table) -> None:
    """Write a numeric table (rows, len(header)) atomically with full precision (``%.17g``):
    numpy formats it, for tables of many GIMPs."""
    import numpy as np

    table = np.asarray(table, dtype=float)
    with atomic_path(Path(path)) as tmp:
        np.savetxt(tmp, table, delimiter=",", fmt="%.17g", header=",".join(header), comments="")


def append_csv_row(path: Path | str, header: Sequence[str], row: Sequence[Value]) -> None:
    """Append one ``row`` (``len(header)`` values) to the table at ``path``.

    The header is written once, when the file is new or empty. An existing file with a
    different header raises ``ValueError`` (naming the file and both headers) and is left as it
    was. The append rewrites existing content + the new row to a temporary file and
    ``os.replace``-s it into place, so a crash never truncates the table or loses earlier rows.
    """
    path = Path(path)
    header = [str(h) for h in header]
    existing = read_csv_header(path)
    if existing is None:
        text = _format_rows(header, [row], len(header))
    else:
        if existing != header:
            raise ValueError(
                f"{path}: existing CSV header {existing!r} differs from the requested header {header!r}"
            )
        with open(path, newline="") as f:
            text = f.read()
        if not text.endswith("\n"):
            text += "\n"
        text += _format_rows(None, [row], len(header))
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            f.write(text)
