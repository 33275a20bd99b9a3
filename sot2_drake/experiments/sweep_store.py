"""The sweep's result store: one JSON line per finished run, consolidated to Parquet.

``DIR/records.jsonl`` gets each record as its run finishes, as one ``write`` of one whole line
on a file opened for appending (so a Ctrl-C or a killed scheduler loses no finished run); a line
cut short by a killed process is dropped on the next open, so no half-written record is ever
read. ``DIR/results.parquet`` is the sweep's records as a table (pyarrow), rewritten
atomically at the end of every sweep (also an interrupted one)::

    import pandas as pd; df = pd.read_parquet("out/sweep/results.parquet")

Records are keyed by ``key``, a hash of the run's scenario text after overrides, controller,
seed and the code (the package's sources, Drake's and NumPy's versions); ``run`` is the same
hash without the code. The store keeps each key once, except that a retried run's record
replaces a failed one (appended: on reading, the last line of a key wins).
"""

import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

RECORDS = "records.jsonl"
PARQUET = "results.parquet"


def _clean(value: Any) -> Any:
    """NaN and infinities as null (JSON has neither); lists and dicts element-wise."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    return value


class ResultStore:
    """Records in ``out/records.jsonl`` by key (see the module docstring)."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.path = self.out / RECORDS
        self.records: dict[str, dict[str, Any]] = {}
        self._runs: dict[str, str] = {}
        """A run's identity → the key of its newest record (any code)."""
        if self.path.is_file():
            self._load()

    def _load(self) -> None:
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):  # a line cut short by a killed writer: not a record
            with open(self.path, "r+b") as file:
                file.truncate(end)
        for line in data[:end].splitlines():
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            self._keep(record)

    def _keep(self, record: dict[str, Any]) -> None:
        self.records.pop(record["key"], None)  # re-inserted: the newest last
        self.records[record["key"]] = record
        if record.get("run"):
            self._runs[record["run"]] = record["key"]

    def newest_of_run(self, run: str) -> dict[str, Any] | None:
        """The newest record of the run ``run`` (its identity without the code), whatever code
        stored it; None if there is none."""
        key = self._runs.get(run)
        return self.records.get(key) if key else None

    def __contains__(self, key: str) -> bool:
        return key in self.records

    def __len__(self) -> int:
        return len(self.records)

    def add(self, record: dict[str, Any], replace: bool = False) -> bool:
        """Appends ``record`` (one whole line, flushed to disk); False if its key is stored,
        unless ``replace`` and the stored record failed (a retried run replaces it)."""
        stored = self.records.get(record["key"])
        if stored is not None and not (replace and stored.get("status") == "failed"):
            return False
        record = _clean(record)
        line = (json.dumps(record, sort_keys=True) + "\n").encode()
        self.out.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            written = os.write(fd, line)
            while written < len(line):  # a short write (rare): finish the same line
                written += os.write(fd, line[written:])
            os.fsync(fd)
        finally:
            os.close(fd)
        self._keep(record)
        return True

    def write_parquet(self, records: Iterable[dict[str, Any]] | None = None) -> Path | None:
        """``results.parquet`` from ``records`` (default: every stored record), atomically
        replaced; None if there are none."""
        rows = [_table_row(r) for r in (self.records.values() if records is None else records)]
        if not rows:
            return None
        import pyarrow as pa
        import pyarrow.parquet as pq

        columns = sorted({name for row in rows for name in row}, key=_column_order)
        table = pa.table({name: _column([row.get(name) for row in rows]) for name in columns})
        path = self.out / PARQUET
        partial = path.with_suffix(".parquet.partial")
        pq.write_table(table, partial)
        os.replace(partial, path)
        return path


FIRST_COLUMNS = ("key", "scenario", "controller", "seed", "status", "objective")


def _column_order(name: str) -> tuple[int, str]:
    if name in FIRST_COLUMNS:
        return (FIRST_COLUMNS.index(name), "")
    return (len(FIRST_COLUMNS) + (0 if "." in name else 1), name)


def _table_row(record: dict[str, Any]) -> dict[str, Any]:
    """A record flattened for the table: each parameter its own column (its dotted key)."""
    row = {k: v for k, v in record.items() if k != "params"}
    row.update(record.get("params", {}))
    return row


def _column(values: Sequence[Any]):
    """A pyarrow array of ``values``; a column of mixed kinds (e.g. a ``choice`` of a number
    and a string) is stored as text."""
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else json.dumps(v) for v in values])


def mean_objective(records: Iterable[dict[str, Any]]) -> float:
    """The mean of the ``objective`` of the finished runs (NaN if none finished)."""
    values = [r["objective"] for r in records if r.get("status") == "ok"
              and r.get("objective") is not None]
    return sum(values) / len(values) if values else math.nan
