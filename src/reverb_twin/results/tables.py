"""Columnar tables in Parquet (pyarrow): written atomically, read back verified.

A table is a mapping of column names to 1-D arrays of equal length. Writers go through
:func:`reverb_twin.results.atomic.atomic_write`, so a kill leaves the old file or the new one; a
table
too large for memory is written chunk by chunk as row groups (:class:`TableWriter`). Readers
turn every failure of a damaged or foreign file into a :class:`ResultsDamagedError` that names
the path, and read only the columns they ask for.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from reverb_twin.results.atomic import atomic_open, atomic_write
from reverb_twin.results.errors import ResultsDamagedError

Columns = Mapping[str, np.ndarray | Sequence[Any]]


def to_arrow(columns: Columns, metadata: Mapping[str, str] | None = None) -> pa.Table:
    """An Arrow table of equal-length columns, with the key-value ``metadata`` of its schema."""
    lengths = {name: len(values) for name, values in columns.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"columns differ in length: {lengths}")
    return pa.table({name: _array(values) for name, values in columns.items()}, metadata=metadata)


def _array(values: np.ndarray | Sequence[Any]) -> pa.Array:
    values = np.asarray(values)
    if values.dtype.kind in "US":
        return pa.array(values.astype(str), type=pa.string())
    return pa.array(values)


def write_table(
    path: str | os.PathLike[str], columns: Columns, metadata: Mapping[str, str] | None = None
) -> Path:
    """Write one table atomically, with the key-value ``metadata`` of its schema; returns the
    path."""
    table = to_arrow(columns, metadata)
    return atomic_write(path, lambda handle: pq.write_table(table, handle, compression="zstd"))


class TableWriter:
    """Writes a table chunk by chunk, one row group each, straight to a temp file that is
    renamed into place when the block ends: memory holds one chunk, whatever the table's size.

    >>> with TableWriter(path) as writer:  # doctest: +SKIP
    ...     for chunk in chunks:
    ...         writer.write(chunk)

    If the block raises, or writes no rows, nothing changes at ``path``.
    """

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        self.rows = 0
        self._stack = contextlib.ExitStack()
        self._handle: IO[bytes] | None = None
        self._writer: pq.ParquetWriter | None = None

    def __enter__(self) -> TableWriter:
        self._handle = self._stack.enter_context(atomic_open(self.path))
        return self

    def write(self, columns: Columns) -> None:
        """Append one chunk of rows; every chunk has the first chunk's columns and types."""
        table = to_arrow(columns)
        if self._writer is None:
            self._writer = pq.ParquetWriter(self._handle, table.schema, compression="zstd")
        elif table.schema != self._writer.schema:
            raise ValueError(f"{self.path}: a chunk's columns differ from the first chunk's")
        self._writer.write_table(table)
        self.rows += table.num_rows

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if self._writer is not None:
            self._writer.close()
        if kind is None and not self.rows:
            kind, error = ValueError, ValueError(f"{self.path}: no rows were written")
            self._stack.__exit__(kind, error, None)
            raise error
        self._stack.__exit__(kind, error, traceback)


def read_table(
    path: str | os.PathLike[str], columns: Sequence[str] | None = None
) -> dict[str, np.ndarray]:
    """The columns of a Parquet table as NumPy arrays (strings as ``str`` arrays)."""
    path = Path(path)
    try:
        table = pq.read_table(path, columns=list(columns) if columns is not None else None)
    except FileNotFoundError:
        raise ResultsDamagedError(f"{path} is missing") from None
    except (OSError, pa.ArrowException, ValueError) as err:
        raise ResultsDamagedError(f"{path} is damaged or not a Parquet table ({err})") from None
    return {name: _numpy(table.column(name)) for name in table.column_names}


def read_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The key-value metadata a table was written with (:func:`write_table`), without reading
    its rows."""
    path = Path(path)
    try:
        metadata = pq.read_schema(path).metadata or {}
    except FileNotFoundError:
        raise ResultsDamagedError(f"{path} is missing") from None
    except (OSError, pa.ArrowException, ValueError) as err:
        raise ResultsDamagedError(f"{path} is damaged or not a Parquet table ({err})") from None
    try:
        return {key.decode(): value.decode() for key, value in metadata.items()}
    except UnicodeDecodeError as err:
        raise ResultsDamagedError(f"{path} has metadata that is not text ({err})") from None


def _numpy(column: pa.ChunkedArray) -> np.ndarray:
    if pa.types.is_string(column.type) or pa.types.is_large_string(column.type):
        return np.asarray(column.to_numpy(zero_copy_only=False), dtype=str)
    return column.to_numpy()


def iter_row_groups(
    path: str | os.PathLike[str], columns: Sequence[str] | None = None
) -> Iterator[dict[str, np.ndarray]]:
    """A table row group by row group, for tables too large to read at once."""
    path = Path(path)
    try:
        file = pq.ParquetFile(path)
        for i in range(file.num_row_groups):
            group = file.read_row_group(i, columns=list(columns) if columns else None)
            yield {name: _numpy(group.column(name)) for name in group.column_names}
    except FileNotFoundError:
        raise ResultsDamagedError(f"{path} is missing") from None
    except (OSError, pa.ArrowException, ValueError) as err:
        raise ResultsDamagedError(f"{path} is damaged or not a Parquet table ({err})") from None
