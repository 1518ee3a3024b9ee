"""Atomic file output: every file previewctl writes appears complete or not at all.

A file is written to a hidden temporary name in its own folder
(``.<name>.partial-<token><suffix>``), flushed to disk (:func:`os.fsync`, a
few milliseconds) and renamed onto its final name with :func:`os.replace`,
which is atomic on POSIX and Windows when both names are in one folder. An
interrupted write (Ctrl-C, an exception, a full disk) leaves the previous
file untouched and removes the temporary one; only a hard kill (SIGKILL,
power loss) can leave a hidden ``.partial-`` file behind, never a partial
file under the final name.

Only a regular file (or a new name) is replaced that way. A target that is
not a regular file -- a character or block device such as ``/dev/null``, a
FIFO, ``/dev/stdout`` or any ``/proc/<pid>/fd`` name -- is written through:
opened and written in place, as ``cp`` and the shell's ``>`` do, so that a
device node is never renamed away. A symbolic link is followed and its
target written (atomically, in the target's folder, when the target is a
regular file); the link itself stays.

A folder of results that belong together (one benchmark of ``previewctl
reproduce``) is built under ``<name>.incomplete`` and swapped in whole by
:func:`staged_folder`: the final name holds the previous complete set or the
new complete set, never a mix (docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import stat
import tomllib
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from ._signals import held
from .errors import ConfigError

__all__ = [
    "OutputError",
    "atomic_path",
    "check_outputs",
    "open_atomic",
    "read_text",
    "read_toml",
    "savefig",
    "staged_files",
    "staged_folder",
    "write_bytes",
    "write_json",
    "write_target",
    "write_text",
]

PARTIAL = ".partial-"
INCOMPLETE = ".incomplete"
PREVIOUS = ".previous"


class OutputError(OSError):
    """An output path that cannot be used: it would overwrite an input, or its folder cannot be written.

    An :class:`OSError`, so that a caller catching file errors catches it; the
    message names the path and the problem.
    """


def _temp_name(path: Path) -> Path:
    return path.with_name(f".{path.stem}{PARTIAL}{secrets.token_hex(4)}{path.suffix}")


def _via_proc(path: Path) -> bool:
    """Whether ``path`` or a link it goes through names an open file descriptor (``/proc``, ``/dev/fd``)."""
    p = os.path.abspath(path)
    for _ in range(40):  # the kernel's own limit on links followed
        parent, name = os.path.split(p)
        p = os.path.join(os.path.realpath(parent), name)
        if p.startswith(("/proc/", "/dev/fd/")):
            return True
        if not os.path.islink(p):
            return False
        p = os.path.normpath(os.path.join(os.path.dirname(p), os.readlink(p)))
    return False


def write_target(path: str | Path) -> tuple[Path, bool]:
    """The file a write to ``path`` goes to, and whether it is written through rather than replaced.

    A symbolic link is followed to its target. ``(target, False)`` for a
    regular file, a new name or a folder (whose error the rename reports);
    ``(path, True)`` for anything else that exists (a device, a FIFO, a
    socket) and for a name that goes through ``/proc`` or ``/dev/fd``
    (``/dev/stdout``): those are opened and written in place.

    Examples
    --------
    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     os.mkfifo(os.path.join(d, "pipe"))
    ...     write_target(os.path.join(d, "pipe"))[1], write_target(os.path.join(d, "new.json"))[1]
    (True, False)
    """
    given = Path(path)
    if os.name == "posix" and _via_proc(given):
        return given, True
    real = Path(os.path.realpath(given))
    try:
        mode = os.stat(real).st_mode
    except OSError:
        return real, False  # a new file (or one we cannot see: the write says why)
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return real, False
    return given, True


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path``; renamed onto ``path`` if the block completes, removed if not.

    The parent folders are created. The temporary name keeps ``path``'s
    suffix, so writers that infer the format from it (matplotlib, numpy)
    still do. The file's data is flushed to disk (:func:`os.fsync`) before
    the rename, so a crash cannot leave an empty file under the final name.
    A symbolic link is followed and its target replaced; a target that is not
    a regular file (a device, a FIFO, ``/dev/stdout``) is yielded itself and
    written in place (:func:`write_target`).
    """
    final, through = write_target(path)
    if through:
        try:
            yield final
        except OutputError:
            raise
        except OSError as exc:
            raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from exc
        return
    tmp = _temp_name(final)
    try:
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            yield tmp
            if tmp.exists():
                with open(tmp, "rb+") as fh:
                    os.fsync(fh.fileno())
            os.replace(tmp, final)
        except OutputError:
            raise
        except OSError as exc:
            # name the file the user asked for, not the temporary one
            raise OutputError(f"{final}: cannot write: {exc.strerror or exc}") from exc
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def open_atomic(path: str | Path, mode: str = "w", *, encoding: str | None = "utf-8",
                newline: str | None = None) -> Iterator[IO[Any]]:
    """``open(path, mode)`` on a temporary name, renamed onto ``path`` when the block completes."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        if mode == "wb":
            with open(tmp, "wb") as fh:
                yield fh
        else:
            with open(tmp, "w", encoding=encoding, newline=newline) as fh:
                yield fh


def write_text(path: str | Path, text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with open_atomic(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with open_atomic(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_json(path: str | Path, data: Any, **dumps: Any) -> Path:
    """``json.dumps(data, **dumps)`` (indent 2 by default) plus a newline, written atomically.

    The JSON is built in memory first: a value that cannot be serialized
    raises before any file is touched.
    """
    dumps.setdefault("indent", 2)
    return write_text(path, json.dumps(data, **dumps) + "\n")


def savefig(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """``fig.savefig`` to ``path`` atomically (the format from ``path``'s suffix unless given)."""
    final = Path(path)
    kwargs.setdefault("format", final.suffix.lstrip(".") or "png")
    with atomic_path(final) as tmp:
        fig.savefig(tmp, **kwargs)
    return final


@contextlib.contextmanager
def staged_folder(final: str | Path) -> Iterator[Path]:
    """Build a folder under ``<final>.incomplete`` and swap it onto ``final`` when the block completes.

    The swap renames the old ``final`` (if any) to ``<final>.previous``, the
    new folder to ``final``, and removes ``<final>.previous``. So ``final``
    is always either absent, the previous complete folder or the new complete
    one; an interrupted run leaves ``<final>.incomplete`` (clearly incomplete,
    removed by the next run) and, if interrupted inside the two renames,
    the previous result as ``<final>.previous``. On an exception the staging
    folder is removed and ``final`` is untouched.
    """
    target = Path(final)
    staging = target.with_name(target.name + INCOMPLETE)
    previous = target.with_name(target.name + PREVIOUS)
    with _naming(target):
        if previous.exists() and not target.exists():
            os.replace(previous, target)  # a run killed inside the swap: the previous result comes back
        _remove(staging)
        staging.mkdir(parents=True)
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    with _naming(target):
        _remove(previous)
        with held():
            if target.exists():
                os.replace(target, previous)
            os.replace(staging, target)
        with contextlib.suppress(OSError):
            _remove(previous)


def _remove(path: Path) -> None:
    """Remove a folder or a file (what an earlier run, or the user, left under one of our names)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextlib.contextmanager
def _naming(path: Path) -> Iterator[None]:
    """Turn an OSError of the block into an :class:`OutputError` naming ``path``."""
    try:
        yield
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from exc


@contextlib.contextmanager
def staged_files(folder: str | Path) -> Iterator[Path]:
    """Write a set of files into a hidden staging folder inside ``folder``, then move them in together.

    For a folder that is not ours alone (``previewctl simulate --out DIR``):
    the files are written under ``DIR/.previewctl-staging-<token>/`` and, when
    the block completes, renamed into ``DIR`` one by one with SIGINT and
    SIGTERM held back, so Ctrl-C cannot leave a mix of old and new files; an
    exception removes the staging folder and leaves ``DIR`` as it was.
    Only a hard kill inside those renames (microseconds) can mix them; each
    file is complete either way.
    """
    d = Path(folder)
    staging = d / f".previewctl-staging-{secrets.token_hex(4)}"
    with _naming(d):
        d.mkdir(parents=True, exist_ok=True)
        staging.mkdir()
    try:
        yield staging
        names = sorted(p.name for p in staging.iterdir())
        with held():
            for name in names:
                os.replace(staging / name, d / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


#: the largest input file read (a config, a CSV reference): 256 MiB
MAX_INPUT_BYTES = 256 * 2**20


def read_text(path: str | Path, *, key: str = "", limit: int = MAX_INPUT_BYTES) -> str:
    """The UTF-8 text of a file the user gave (a config, a CSV), or a :class:`ConfigError` in one line.

    The message names the file (after ``key``, the config key that named it,
    when given) and the problem: it cannot be read (missing, a folder, no
    permission), it is not a regular file (a FIFO or a device such as
    ``/dev/zero``, which would block or never end), it is larger than
    ``limit`` bytes, or it is not UTF-8, with the offending byte, its line
    and what to do. A UTF-8 byte-order mark is skipped.
    """
    p = Path(path)
    where = f"{key}: " if key else ""
    try:
        st = os.stat(p)
        if not stat.S_ISREG(st.st_mode) and not stat.S_ISDIR(st.st_mode):  # a folder: open says so
            raise ConfigError(f"{where}{p}: cannot read: not a regular file (a FIFO, a device or a "
                              "socket); give a file")
        if st.st_size > limit:
            raise ConfigError(f"{where}{p}: {st.st_size} bytes, larger than the limit of {limit} bytes "
                              "for an input file")
        with open(p, "rb") as fh:
            raw = fh.read(limit + 1)  # a file that grows while it is read is still bounded
        if len(raw) > limit:
            raise ConfigError(f"{where}{p}: larger than the limit of {limit} bytes for an input file")
    except OSError as exc:
        raise ConfigError(f"{where}{p}: cannot read: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(
            f"{where}{p}: not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line}); "
            "save the file as UTF-8"
        ) from None


def read_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a TOML file the user gave, or a :class:`ConfigError` in one line naming it.

    Read by :func:`read_text` (missing, not a regular file, too large or not
    UTF-8: one line that says so); it must be valid TOML, nested at most as
    deep as Python's parser can follow (a deeper one is refused, not a
    RecursionError).
    """
    p = Path(path)
    text = read_text(p)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p.name}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{p.name}: not valid TOML here: its arrays or tables are nested too deeply "
                          "for the parser") from None


def load_toml(path: str | Path, parse: Callable[[dict[str, Any]], Any]) -> Any:
    """``parse`` of a TOML file's tables; every :class:`ConfigError` starts with the file's name.

    The file is read by :func:`read_text` (missing, unreadable or not UTF-8:
    one line that says so) and must be valid TOML.
    """
    p = Path(path)
    data = read_toml(p)
    try:
        return parse(data)
    except ConfigError as exc:
        raise ConfigError(f"{p.name}: {exc}") from None


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_outputs(outputs: Iterable[str | Path], inputs: Iterable[str | Path]) -> None:
    """Raise :class:`OutputError` if an output path is one of the inputs (the same file, by any name).

    Parameters
    ----------
    outputs : paths the command will write
    inputs : paths it reads (a config file, a CSV it names)
    """
    ins = [Path(p) for p in inputs]
    for out in (Path(p) for p in outputs):
        for src in ins:
            if _same_file(out, src) or out.resolve() == src.resolve():
                raise OutputError(f"{out}: refusing to write over the input file {src}; "
                                  "choose another output path")
