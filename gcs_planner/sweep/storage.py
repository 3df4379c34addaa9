"""A sweep's results on disk: ``DIR/results.csv`` (rewritten every few seconds and at the end, so an
interrupted sweep keeps what it finished) and ``DIR/results.parquet`` (at the end).

A re-run reads the file back and skips the cases whose ``case_key`` has a row with
``status = "ok"``; failed rows are run again.  Rows of cases that are not in the current
spec are kept, after the spec's.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Iterable, Sequence

__all__ = ["ResultStore", "clean"]

CSV = "results.csv"
PARQUET = "results.parquet"


def clean(v: Any) -> Any:
    """A value for CSV/JSON: NaN and pandas' missing values become None, numpy scalars Python's."""
    if v is None:
        return None
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class ResultStore:
    """The rows of ``out_dir`` by case key."""

    def __init__(self, out_dir: Path) -> None:
        self.dir = Path(out_dir)
        self.rows: dict[str, dict[str, Any]] = {}
        self.columns: list[str] = []
        path = self.dir / CSV
        if path.is_file():
            import pandas as pd

            df = pd.read_csv(
                path, dtype={"date": "string", "season": "string", "t_start_utc": "string"}, keep_default_na=True
            )
            self.columns = list(df.columns)
            for rec in df.to_dict(orient="records"):
                row = {k: clean(v) for k, v in rec.items()}
                if isinstance(row.get("survives"), str):
                    row["survives"] = row["survives"] == "True"
                if row.get("case_key"):
                    self.rows[str(row["case_key"])] = row

    def finished(self) -> set[str]:
        """Keys of the cases with an ``ok`` row."""
        return {k for k, r in self.rows.items() if r.get("status") == "ok"}

    def add(self, rows: Iterable[dict[str, Any]]) -> None:
        for r in rows:
            for k in r:
                if k not in self.columns:
                    self.columns.append(k)
            self.rows[str(r["case_key"])] = r

    def ordered(self, keys: Sequence[str]) -> list[dict[str, Any]]:
        """The rows of ``keys`` that exist, in that order, then the others."""
        first = [self.rows[k] for k in keys if k in self.rows]
        inside = set(keys)
        return first + [r for k, r in self.rows.items() if k not in inside]

    def _frame(self, keys: Sequence[str]) -> Any:
        import pandas as pd

        return pd.DataFrame(self.ordered(keys), columns=self.columns)

    def write_csv(self, keys: Sequence[str]) -> Path:
        """Rewrite ``results.csv`` (atomically) with the rows, the spec's first."""
        self.dir.mkdir(parents=True, exist_ok=True)
        path = self.dir / CSV
        tmp = path.with_suffix(".csv.tmp")
        self._frame(keys).to_csv(tmp, index=False)
        os.replace(tmp, path)
        return path

    def write_parquet(self, keys: Sequence[str]) -> Path:
        """Write ``results.parquet`` (pyarrow)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.dir.mkdir(parents=True, exist_ok=True)
        path = self.dir / PARQUET
        rows = self.ordered(keys)
        table = pa.Table.from_pylist([{c: r.get(c) for c in self.columns} for r in rows])
        pq.write_table(table, path)
        return path
