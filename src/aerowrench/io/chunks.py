"""Tables in blocks of rows: bounded-memory reading of CSV / Parquet logs and streamed output files.

:func:`table_blocks` reads a log in the table schema (:mod:`aerowrench.io.tabular`) block by block
(pandas chunks of a CSV file, record batches of a Parquet file's row groups), each block validated
by :func:`~aerowrench.io.tabular.log_from_frame` exactly as :func:`~aerowrench.io.tabular.read_table`
validates a whole file, plus time increasing across blocks. :class:`BlockWriter` writes an output
table block by block (``pyarrow.parquet.ParquetWriter``, or appended CSV), to a temporary file that
replaces the target only when complete.
"""

from __future__ import annotations

import csv
import io
import pickle
import sys
import tempfile
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import pandas as pd

from ..atomic import atomic_path
from ..errors import LogError
from . import tabular
from .tabular import MeasurementLog, log_from_frame

__all__ = ["table_blocks", "BlockWriter", "BlockSpool", "CHUNK_ROWS"]

#: Rows per block: a few MB of measurements, long enough that per-block costs vanish.
CHUNK_ROWS = 65_536


def _csv_frames(path: Path, rows: int, meta: dict) -> tuple[Iterator[pd.DataFrame], int]:
    n_comments = 0
    with open(path, newline="", encoding="utf-8", errors="replace") as fh:
        header_line = fh.readline()
        while header_line.startswith("#"):
            if n_comments == 0 and hasattr(tabular, "_csv_declaration"):
                meta.update(tabular._csv_declaration(header_line, path))
            n_comments += 1
            header_line = fh.readline()
    if not header_line.strip():
        raise LogError(f"{path}: empty file (no header line)")
    header = next(csv.reader(io.StringIO(header_line)))
    w = tabular._csv_tail_check(path, len(header))
    if w:
        meta["warnings"].append(w)

    def frames():
        try:
            reader = pd.read_csv(path, low_memory=False, skiprows=n_comments, chunksize=rows,
                                 **tabular._CSV_FLOAT)
            with reader:
                yield from reader
        except pd.errors.EmptyDataError as e:
            raise LogError(f"{path}: empty file ({e})") from e
        except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
            raise LogError(f"{path}: malformed CSV: {e}") from e

    return frames(), 2 + n_comments


def _parquet_frames(path: Path, rows: int, meta: dict) -> Iterator[pd.DataFrame]:
    try:
        import pyarrow.parquet as pq

        # buffered column reads: a large row group is not decoded whole in advance
        pf = pq.ParquetFile(path, buffer_size=1 << 20, pre_buffer=False)
        md = pf.schema_arrow.metadata or {}
    except Exception as e:  # pyarrow raises ArrowInvalid, OSError, ...
        raise LogError(f"{path}: cannot read Parquet file ({type(e).__name__}: {e})") from e
    tabular.read_parquet_meta(md, meta)

    def frames():
        try:
            # one thread: the decoder threads each keep an arena (~25 MB), for no gain on a long log
            batches = pf.iter_batches(batch_size=rows, use_threads=False)
            for b in batches:
                yield b.to_pandas()
        except LogError:
            raise
        except Exception as e:
            raise LogError(f"{path}: cannot read Parquet file ({type(e).__name__}: {e})") from e

    return frames()


def table_blocks(path, rows: int = CHUNK_ROWS, **kwargs) -> Iterator[tuple[int, MeasurementLog]]:
    """``(first row, block)`` of a CSV / Parquet log, ``rows`` rows at a time (the last one shorter).

    Keyword arguments go to :func:`~aerowrench.io.tabular.log_from_frame` (``nan_policy``,
    ``allow_missing_position``, ...). Raises :class:`~aerowrench.errors.LogError` as
    :func:`~aerowrench.io.tabular.read_table` does, naming the file and the row.
    """
    path = Path(path)
    fmt = tabular._fmt(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    size = path.stat().st_size
    if size == 0:
        raise LogError(f"{path}: empty file")
    limit = getattr(tabular, "MAX_LOG_BYTES", None)
    if limit is not None and size > limit:
        raise LogError(f"{path}: {size:,} bytes is too large for a log (limit {limit:,} bytes)")
    meta: dict = {"source": str(path), "format": fmt, "warnings": []}
    if fmt == "csv":
        frames, line0 = _csv_frames(path, rows, meta)
    else:
        frames, line0 = _parquet_frames(path, rows, meta), None
    r0, t_last = 0, None
    for df in frames:
        m = {**meta, "warnings": list(meta["warnings"])}
        blk = log_from_frame(df, source=str(path), meta=m, _line_offset=None if line0 is None else line0 + r0,
                             **kwargs)
        if t_last is not None and len(blk) and not blk.t[0] > t_last:
            where = f"row {r0}" + ("" if line0 is None else f" (line {r0 + line0})")
            raise LogError(f"{path}: column t is not strictly increasing: {where} has t={blk.t[0]!r} after "
                           f"t={t_last!r}")
        if len(blk):
            t_last = float(blk.t[-1])
        yield r0, blk
        r0 += len(df)
    if r0 == 0:
        raise LogError(f"{path}: no data rows (header only)")


class BlockWriter:
    """An output table written block by block: Parquet (``ParquetWriter``) or CSV (17 digits, exact).

    Use as a context manager; the file appears, whole, when the block ends without an error.
    Every block must have the first block's columns (dtypes are cast to the first block's).
    """

    def __init__(self, path):
        self.path = Path(path)
        self._stack = ExitStack()
        self._writer = None
        self._schema = None
        self._tmp = None
        self.rows = 0

    def __enter__(self) -> BlockWriter:
        self._tmp = self._stack.enter_context(atomic_path(self.path))
        return self

    def write(self, df: pd.DataFrame) -> None:
        if self.path.suffix == ".parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(df, preserve_index=False)
            if self._writer is None:
                self._schema = table.schema
                # no dictionary pages: a float column has few repeated values (7x faster, smaller)
                self._writer = pq.ParquetWriter(self._tmp, self._schema, use_dictionary=False)
            elif table.schema != self._schema:
                table = table.cast(self._schema)
            self._writer.write_table(table)
        else:
            df.to_csv(self._tmp, mode="w" if self.rows == 0 else "a", header=self.rows == 0, index=False,
                      float_format="%.17g")
        self.rows += len(df)

    def __exit__(self, *exc) -> bool:
        if self._writer is not None:
            try:
                self._writer.close()
            except BaseException:
                self._stack.__exit__(*sys.exc_info())
                raise
        return self._stack.__exit__(*exc)


class BlockSpool:
    """Validated blocks kept on disk between two passes over a log (the file is parsed once).

    :meth:`put` writes a block to a temporary folder (pickled arrays: read back at disk speed,
    without parsing or validating again); iterating the spool
    gives them again, in order. :meth:`close` (or garbage collection) removes the folder.
    """

    def __init__(self, dir=None):
        self._dir = tempfile.TemporaryDirectory(prefix="aerowrench-blocks-", dir=dir)
        self._paths: list[Path] = []

    def put(self, blk) -> None:
        p = Path(self._dir.name) / f"{len(self._paths):06d}.pkl"
        with open(p, "wb") as fh:
            pickle.dump(blk, fh, protocol=pickle.HIGHEST_PROTOCOL)
        self._paths.append(p)

    def __iter__(self) -> Iterator:
        for p in self._paths:
            with open(p, "rb") as fh:
                yield pickle.load(fh)  # noqa: S301 - written by this process just before

    def close(self) -> None:
        self._dir.cleanup()
