"""Controller kinds: one declaration per kind, one option schema, a registry users can add to.

>>> import previewctl as pc
>>> "apc" in pc.kinds.names() and "preview" in pc.kinds.names()
True
>>> pc.kinds.get("self_tuning").option("window").default
100

A kind of your own is a :class:`Kind` in a module of yours, registered with
:func:`register` or named by its import path (``[design] kind =
"mypackage.module:KIND"`` in a TOML file, or ``kind = ...`` in a campaign,
which also loads it on Dask workers). See ``docs/architecture.md``.
"""

from __future__ import annotations

from .hooks import Column, LimitSeries
from .registry import BUILTIN, BUNDLE, Kind, get, kind_of, names, register, runtime_of, unregister
from .schema import REQUIRED, Option, import_object

__all__ = [
    "BUILTIN",
    "BUNDLE",
    "REQUIRED",
    "Column",
    "Kind",
    "LimitSeries",
    "Option",
    "get",
    "import_object",
    "kind_of",
    "names",
    "register",
    "runtime_of",
    "unregister",
]
