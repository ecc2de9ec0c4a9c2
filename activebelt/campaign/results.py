"""The campaign's tables: one row per case from the store, written as results.parquet (pyarrow).

Columns: ``case`` (index in the sample list), ``key``, ``status`` ("ok", "failed" or "missing"),
``error``, one ``factor.<name>`` column per factor, every summary.json key (or the spec's ``keep``
list), the extra figures of a sensitivity run, ``wall_s``, ``worker`` and ``command`` (the shell
command that reruns the case alone). A value that is a table or list in summary.json is kept as its
JSON text.
"""

from __future__ import annotations

import json
from pathlib import Path

from activebelt.campaign.cases import Case
from activebelt.campaign.store import Store

FACTOR_PREFIX = "factor."


def rows(cases: list[Case], store: Store, keep: tuple[str, ...] = ()) -> list[dict]:
    """One dict per case (in sample order), from the stored records."""
    out = []
    for c in cases:
        rec = store.get(c.key) or {}
        row = {
            "case": c.index,
            "key": c.key,
            "status": rec.get("status", "missing"),
            "error": rec.get("error"),
        }
        row.update({FACTOR_PREFIX + k: v for k, v in c.factors.items()})
        summary = rec.get("summary") or {}
        # a summary key that names one of the row's own columns keeps its value under "summary."
        own = set(row)
        row.update({("summary." + k if k in own else k): v for k, v in summary.items()
                    if not keep or k in keep})
        row.update(rec.get("extra") or {})
        row["wall_s"] = rec.get("wall_s")
        row["worker"] = rec.get("worker")
        row["command"] = c.command(store.run_dir(c.key))
        out.append(row)
    return out


def _column(values: list) -> list:
    """Values of one column made one type: numbers (ints stay ints when all are), bools, or text."""
    present = [v for v in values if v is not None]
    if all(isinstance(v, bool) for v in present):
        return values
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        if all(isinstance(v, int) for v in present):
            return values
        return [None if v is None else float(v) for v in values]
    return [None if v is None else v if isinstance(v, str) else json.dumps(v, sort_keys=True) for v in values]


def write_parquet(table_rows: list[dict], path: str | Path) -> None:
    """``table_rows`` as a parquet file (columns in first-seen order; a key a row lacks is null)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    names: dict[str, None] = {}
    for r in table_rows:
        names.update(dict.fromkeys(r))
    cols = {n: _column([r.get(n) for r in table_rows]) for n in names}
    table = pa.table({n: pa.array(v) for n, v in cols.items()}) if table_rows else pa.table({})
    path = Path(path)
    tmp = path.with_name(f".tmp-{path.name}")  # atomic, as every file of the folder
    pq.write_table(table, tmp)
    tmp.replace(path)


def read_parquet(path: str | Path) -> list[dict]:
    """The rows of a results.parquet (for tests and reports)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()
