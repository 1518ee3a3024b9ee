"""The store of a campaign: a directory of Parquet parts, one row per case, written atomically.

Layout of ``STORE``::

    STORE/campaign.json          what the store holds: the campaign's fingerprint, name, cases, columns
    STORE/cases/part-*.parquet   the rows, one part per finished task (written to a temporary
                                 name, then renamed: a part is complete or absent)
    STORE/worst/traces.parquet   the re-simulated worst cases with their traces (the report)
    STORE/report.md, STORE/figures/*.png

A rerun of the same campaign reads the ``case_id`` column of the parts and runs only the
missing cases; a store of another campaign (another fingerprint) is refused.
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..errors import ConfigError

__all__ = ["finished_cases", "open_store", "read_cases", "write_atomic", "write_part"]


def write_atomic(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a rename."""
    tmp = path.with_name(f".tmp-{uuid.uuid4().hex[:8]}-{path.name}")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    return path


def open_store(path: str | Path, info: dict[str, Any], *, fresh: bool = False) -> Path:
    """Create the store, or check that it holds this campaign (``info["fingerprint"]``).

    ``fresh`` deletes the parts of an earlier run first (of this or another campaign).

    Raises
    ------
    ConfigError
        The store holds another campaign (and ``fresh`` is false).
    """
    root = Path(path)
    cases = root / "cases"
    meta = root / "campaign.json"
    if fresh and cases.is_dir():
        for part in cases.glob("*.parquet"):
            part.unlink()
    elif meta.is_file():
        old = json.loads(meta.read_text(encoding="utf-8"))
        if old.get("fingerprint") != info["fingerprint"] and any(cases.glob("part-*.parquet")):
            raise ConfigError(
                f"{root}: the store holds another campaign ({old.get('name')!r}, fingerprint "
                f"{old.get('fingerprint')}; this one is {info['fingerprint']}): give another --out, or "
                "--fresh to delete its rows and start over"
            )
    cases.mkdir(parents=True, exist_ok=True)
    write_atomic(meta, json.dumps(info, indent=2, default=str).encode())
    return root


def _parts(root: Path) -> list[Path]:
    return sorted((root / "cases").glob("part-*.parquet"))


def write_part(root: Path, table: Any) -> Path:
    """Write one task's rows as a new part (atomically)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    first = int(table.column("case_id")[0].as_py()) if table.num_rows else 0
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    name = f"part-{first:010d}-{uuid.uuid4().hex[:8]}.parquet"
    return write_atomic(root / "cases" / name, sink.getvalue().to_pybytes())


def finished_cases(path: str | Path) -> FloatArray:
    """The ``case_id`` of every stored row, sorted (empty for a new store)."""
    import pyarrow.parquet as pq

    parts = _parts(Path(path))
    if not parts:
        return np.zeros(0, dtype=np.int64)
    ids = [pq.read_table(p, columns=["case_id"]).column("case_id").to_numpy() for p in parts]
    return np.unique(np.concatenate(ids))


def read_cases(path: str | Path) -> Any:
    """Every stored row as one ``pyarrow.Table``, sorted by ``case_id``.

    Raises
    ------
    FileNotFoundError
        ``path`` is not a campaign store (no ``campaign.json``).
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    root = Path(path)
    if not (root / "campaign.json").is_file():
        raise FileNotFoundError(
            f"{root} is not a campaign store (no campaign.json): run previewctl sweep first"
        )
    parts = _parts(root)
    if not parts:
        raise FileNotFoundError(f"{root} holds no rows yet")
    table = pa.concat_tables([pq.read_table(p) for p in parts])
    table = table.take(pc.sort_indices(table, [("case_id", "ascending")]))
    ids = table.column("case_id").to_numpy()
    if ids.size > 1 and np.any(ids[1:] == ids[:-1]):
        keep = np.concatenate([[True], ids[1:] != ids[:-1]])
        table = table.filter(pa.array(keep))
    return table
