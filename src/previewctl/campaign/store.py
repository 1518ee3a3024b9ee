"""The store of a campaign: a directory of Parquet parts, one row per case, written atomically.

Layout of ``STORE``::

    STORE/campaign.json          what the store holds: the campaign's fingerprint, the library
                                 version, name, cases, columns, the description
    STORE/.lock                  held by the sweep that writes the store (:mod:`.lock`)
    STORE/cases/part-*.parquet   the rows, one part per finished task (written to a temporary
                                 name, flushed to disk, then renamed: a part is complete or absent)
    STORE/cases/manifest.jsonl   one line per part: its name, SHA-256, size, rows, fingerprint
                                 and library version (written before the part's rename)
    STORE/damaged/               parts that failed their check, moved aside by a sweep
    STORE/worst/traces.parquet   the re-simulated worst cases with their traces (the report)
    STORE/report.md, STORE/figures/*.png

Every part carries its campaign's fingerprint and the library version (in its manifest line
and in its Parquet metadata): a sweep refuses a store holding rows of another campaign or of
another version, with or without ``campaign.json``. A part whose bytes no longer match its
checksum (a truncated copy, flipped bits) is *damaged*: :func:`scan_parts` finds it,
:func:`open_store` moves it to ``STORE/damaged/`` (its cases are run again) and
:func:`read_cases` leaves it out, each with a one-line :class:`StoreWarning`. A rerun of the
same campaign reads the ``case_id`` column of the sound parts and runs only the missing cases.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import FloatArray
from .._version import __version__
from ..errors import ConfigError

__all__ = [
    "MANIFEST",
    "PartScan",
    "StoreWarning",
    "finished_cases",
    "open_store",
    "read_cases",
    "read_info",
    "scan_parts",
    "write_atomic",
    "write_part",
]

#: the manifest of the parts, in ``STORE/cases``
MANIFEST = "manifest.jsonl"
#: temporary names a writer leaves behind only when it is killed mid-write (this module's and
#: previewctl._atomic's); a sweep holding the lock removes them
LEFTOVERS = (".tmp-*", ".*.partial-*")


class StoreWarning(UserWarning):
    """Something in a store is not as written: a damaged part left out, duplicate rows (one line each)."""


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _discard(tmp: Path) -> None:
    with contextlib.suppress(OSError):
        tmp.unlink()


def _write_tmp(path: Path, data: bytes) -> Path:
    """``data`` in a new temporary file beside ``path``, flushed to disk; removed again if the write
    is interrupted (Ctrl-C, an error): only a hard kill leaves a ``.tmp-*`` file, which the next
    sweep removes (:func:`open_store`)."""
    tmp = path.with_name(f".tmp-{uuid.uuid4().hex[:8]}-{path.name}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        _discard(tmp)
        raise
    return tmp


def write_atomic(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory, flushed to disk
    (``fsync``) before the rename."""
    tmp = _write_tmp(path, data)
    try:
        os.replace(tmp, path)
    except BaseException:
        _discard(tmp)
        raise
    _fsync_dir(path.parent)
    return path


def read_info(root: Path) -> dict[str, Any] | None:
    """``campaign.json`` of the store (``None`` without one).

    Raises
    ------
    ConfigError
        It exists but is not a JSON object (a one-line message saying what to do).
    """
    meta = root / "campaign.json"
    if not meta.is_file():
        return None
    try:
        info = json.loads(meta.read_text(encoding="utf-8"))
        if not isinstance(info, dict) or "fingerprint" not in info:
            raise ValueError("not a campaign description (no fingerprint)")
    except (ValueError, OSError) as exc:
        raise ConfigError(
            f"{meta} is damaged ({type(exc).__name__}: {str(exc).splitlines()[0][:80]}); delete it and "
            "rerun the sweep with its campaign file: it is rebuilt, and the parts' fingerprints keep "
            "other campaigns' rows out"
        ) from None
    return info


def _manifest(root: Path) -> dict[str, dict[str, Any]]:
    """The manifest's entries by part name (a line cut short by a crash is skipped: its part was
    never renamed into place)."""
    path = root / "cases" / MANIFEST
    out: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return out
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            entry = json.loads(line)
        except ValueError:
            continue
        if isinstance(entry, dict) and isinstance(entry.get("part"), str):
            out[entry["part"]] = entry
    return out


def write_part(root: Path, table: Any) -> Path:
    """Write one task's rows as a new part: the file flushed to disk, its manifest line appended and
    flushed, then the rename (a crash leaves a complete, listed part or none)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = dict(table.schema.metadata or {})
    fingerprint = meta.get(b"previewctl.fingerprint", b"").decode()
    meta[b"previewctl.version"] = __version__.encode()
    table = table.replace_schema_metadata(meta)
    first = int(table.column("case_id")[0].as_py()) if table.num_rows else 0
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    data = sink.getvalue().to_pybytes()
    name = f"part-{first:010d}-{uuid.uuid4().hex[:8]}.parquet"
    final = root / "cases" / name
    tmp = _write_tmp(final, data)
    entry = {
        "part": name,
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
        "rows": table.num_rows,
        "fingerprint": fingerprint,
        "version": __version__,
    }
    try:
        with open(root / "cases" / MANIFEST, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(entry) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    except BaseException:
        # interrupted (Ctrl-C) or failed before the rename: no part, no temporary file; a
        # manifest line of a part that does not exist lists nothing
        _discard(tmp)
        raise
    _fsync_dir(final.parent)
    return final


@dataclass(frozen=True)
class PartScan:
    """The parts of a store, checked against the manifest.

    Attributes
    ----------
    sound : list of Path
        Parts whose bytes match their checksum (or, without a manifest line, that read whole).
    damaged : list of (Path, str)
        Parts that do not: a truncated file, flipped bits, a file that is not Parquet; with why.
    owners : dict of Path to (str, str)
        The fingerprint and library version each sound part was written with.
    """

    sound: list[Path] = field(default_factory=list)
    damaged: list[tuple[Path, str]] = field(default_factory=list)
    owners: dict[Path, tuple[str, str]] = field(default_factory=dict)

    def foreign(self, fingerprint: str) -> list[Path]:
        """The sound parts written for another campaign than ``fingerprint``."""
        return [p for p in self.sound if self.owners[p][0] != fingerprint]

    def other_version(self) -> list[Path]:
        """The sound parts written by another version of the library."""
        return [p for p in self.sound if self.owners[p][1] != __version__]


def _parts(root: Path) -> list[Path]:
    return sorted((root / "cases").glob("part-*.parquet"))


def scan_parts(path: str | Path) -> PartScan:
    """Check every part of the store at ``path`` (its size and SHA-256 against the manifest)."""
    import pyarrow.parquet as pq

    root = Path(path)
    listed = _manifest(root)
    scan = PartScan()
    for part in _parts(root):
        entry = listed.get(part.name)
        data = part.read_bytes()
        if entry is not None:
            if len(data) != entry.get("bytes"):
                scan.damaged.append((part, f"{len(data)} bytes instead of {entry.get('bytes')} (truncated?)"))
                continue
            if hashlib.sha256(data).hexdigest() != entry.get("sha256"):
                scan.damaged.append((part, "its bytes do not match its SHA-256 checksum"))
                continue
            scan.sound.append(part)
            scan.owners[part] = (str(entry.get("fingerprint")), str(entry.get("version")))
            continue
        try:  # a part of a store written before the manifest: read it whole
            import pyarrow as pa

            table = pq.read_table(pa.BufferReader(data))
        except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...: all mean "not readable"
            scan.damaged.append((part, f"not a readable Parquet file ({type(exc).__name__})"))
            continue
        meta = table.schema.metadata or {}
        scan.sound.append(part)
        scan.owners[part] = (
            meta.get(b"previewctl.fingerprint", b"").decode(),
            meta.get(b"previewctl.version", b"").decode() or "(no version recorded)",
        )
    return scan


def _clean_leftovers(root: Path) -> None:
    for folder in (root, root / "cases", root / "worst", root / "figures"):
        if folder.is_dir():
            for pattern in LEFTOVERS:
                for tmp in folder.glob(pattern):
                    with contextlib.suppress(OSError):
                        tmp.unlink()


def _move_aside(root: Path, damaged: list[tuple[Path, str]], notify: Any) -> None:
    aside = root / "damaged"
    aside.mkdir(exist_ok=True)
    for part, why in damaged:
        shutil.move(str(part), aside / part.name)
        if notify is not None:
            notify(f"{part}: damaged ({why}); moved to {aside}/, its cases are run again")


def open_store(path: str | Path, info: dict[str, Any], *, fresh: bool = False, notify: Any = None) -> Path:
    """Create the store, or check that it holds this campaign (``info["fingerprint"]``) of this version.

    Call it holding the store's lock (:func:`.lock.store_lock`): it removes the temporary files
    a killed writer left, and moves damaged parts to ``STORE/damaged/`` (``notify`` is called
    with a one-line note for each). ``fresh`` deletes the parts of an earlier run first (of this
    or another campaign).

    Raises
    ------
    ConfigError
        The store holds another campaign or rows of another version of the library (and
        ``fresh`` is false), or its ``campaign.json`` is damaged.
    """
    root = Path(path)
    cases = root / "cases"
    if fresh and cases.is_dir():
        for part in cases.glob("*.parquet"):
            part.unlink()
        with contextlib.suppress(FileNotFoundError):
            (cases / MANIFEST).unlink()
    _clean_leftovers(root)
    old = None if fresh else read_info(root)
    scan = scan_parts(root)
    if scan.sound and old is not None and old.get("fingerprint") != info["fingerprint"]:
        raise ConfigError(
            f"{root}: the store holds another campaign ({old.get('name')!r}, fingerprint "
            f"{old.get('fingerprint')}; this one is {info['fingerprint']}): give another --out, or "
            "--fresh to delete its rows and start over"
        )
    foreign = scan.foreign(info["fingerprint"])
    if foreign:
        raise ConfigError(
            f"{root}: {len(foreign)} of its {len(scan.sound)} parts hold rows of another campaign "
            f"(fingerprint {scan.owners[foreign[0]][0] or 'none'}; this one is {info['fingerprint']}): "
            "give another --out, or --fresh to delete its rows and start over"
        )
    versions = scan.other_version()
    if versions:
        raise ConfigError(
            f"{root}: its rows were written by previewctl {scan.owners[versions[0]][1]}, this is "
            f"{__version__}, whose rows may differ: give a new store (another --out), or --fresh to "
            "delete them and start over"
        )
    if scan.damaged:
        _move_aside(root, scan.damaged, notify)
    cases.mkdir(parents=True, exist_ok=True)
    write_atomic(
        root / "campaign.json", json.dumps({**info, "version": __version__}, indent=2, default=str).encode()
    )
    return root


def finished_cases(path: str | Path) -> FloatArray:
    """The ``case_id`` of every row of the store's sound parts, sorted, each once (empty for a new store)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = scan_parts(path).sound
    if not parts:
        return np.zeros(0, dtype=np.int64)
    ids = [
        pq.read_table(pa.BufferReader(p.read_bytes()), columns=["case_id"]).column("case_id").to_numpy()
        for p in parts
    ]
    return np.unique(np.concatenate(ids))


def read_cases(path: str | Path) -> Any:
    """Every stored row as one ``pyarrow.Table``, sorted by ``case_id``.

    Only the sound parts of the store's campaign are read. A damaged part is left out and a row
    stored twice (the same ``case_id`` in two parts) is kept once; each is flagged by a one-line
    :class:`StoreWarning`, and the table's schema metadata counts them
    (``previewctl.damaged_parts``, ``previewctl.duplicate_rows``) for the report.

    Raises
    ------
    FileNotFoundError
        ``path`` is not a campaign store (no ``campaign.json``), or it holds no rows.
    ConfigError
        ``campaign.json`` is damaged, or parts of another campaign are mixed in.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    root = Path(path)
    info = read_info(root)
    if info is None:
        raise FileNotFoundError(
            f"{root} is not a campaign store (no campaign.json): run previewctl sweep first"
        )
    scan = scan_parts(root)
    for part, why in scan.damaged:
        warnings.warn(
            f"{part}: damaged ({why}); its rows are left out (a rerun of the sweep runs them again)",
            StoreWarning,
            stacklevel=2,
        )
    foreign = scan.foreign(info["fingerprint"])
    if foreign:
        raise ConfigError(
            f"{root}: {len(foreign)} of its {len(scan.sound)} parts hold rows of another campaign than "
            f"campaign.json's (fingerprint {scan.owners[foreign[0]][0] or 'none'}, not "
            f"{info['fingerprint']}); move them out of {root / 'cases'}"
        )
    if not scan.sound:
        raise FileNotFoundError(f"{root} holds no rows yet")
    table = pa.concat_tables([pq.read_table(pa.BufferReader(p.read_bytes())) for p in scan.sound])
    table = table.take(pc.sort_indices(table, [("case_id", "ascending")]))
    ids = table.column("case_id").to_numpy()
    dup = np.concatenate([[False], ids[1:] == ids[:-1]]) if ids.size else np.zeros(0, dtype=bool)
    count = int(dup.sum())
    if count:
        table = table.filter(pa.array(~dup))
        warnings.warn(
            f"{root}: {count} rows store a case that another row stores already (cases "
            f"{', '.join(str(i) for i in np.unique(ids[dup])[:5])}{', ...' if count > 5 else ''}); "
            "each case is read once",
            StoreWarning,
            stacklevel=2,
        )
    meta = dict(table.schema.metadata or {})
    meta[b"previewctl.duplicate_rows"] = str(count).encode()
    meta[b"previewctl.damaged_parts"] = str(len(scan.damaged)).encode()
    return table.replace_schema_metadata(meta)
