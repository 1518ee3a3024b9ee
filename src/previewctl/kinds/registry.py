"""The registry of controller kinds: one declaration per kind, read by every generic layer.

A *kind* of controller (the fixed preview law, APC, MRAC, the self-tuning
controller, a user's own) is declared once, as a :class:`Kind`: its name, its
design function, the design-bundle keywords it takes (``Q, R, horizon, gamma,
form, method, Qx, preview_disturbance``: :class:`previewctl.design.PreviewSpec`),
its own options (:class:`~previewctl.kinds.schema.Option`), the classes of its
designs and runtimes, and optional hooks: a faster kernel, the loop's
spectral radius, how it starts, its preview gains, a JSON description. The
simulation, the TOML configurations, the CLI, the plots and the campaigns
read the declaration; none of them names a concrete controller class.

The built-in kinds are declared in :mod:`previewctl.controllers` and loaded on
first use (as entry points would be); a user's kind is :func:`register`-ed, or
named by its import path (``"mypackage.module:KIND"``), which also reaches
other processes (the CLI, Dask workers): :func:`get` imports it there.

This module is layer 0: it names no controller class.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from ..options import unknown
from .hooks import Column, LimitSeries
from .schema import REQUIRED, Option, import_object

__all__ = [
    "BUILTIN",
    "BUNDLE",
    "Kind",
    "get",
    "kind_of",
    "names",
    "register",
    "runtime_of",
    "unregister",
]

#: the design bundle: the preview design's keywords, shared by every kind that designs a preview law
#: (:class:`previewctl.design.PreviewSpec`), in the order of :func:`~previewctl.design_preview`
BUNDLE: tuple[str, ...] = ("Q", "R", "horizon", "gamma", "form", "method", "Qx", "preview_disturbance")

#: the built-in kinds and where they are declared (loaded on first use)
BUILTIN: dict[str, str] = {
    "preview": "previewctl.controllers.preview:KIND",
    "apc": "previewctl.controllers.apc:KIND",
    "mrac": "previewctl.controllers.mrac:KIND",
    "self_tuning": "previewctl.controllers.self_tuning:KIND",
    "output_feedback": "previewctl.controllers.output_feedback:KIND",
    "constrained": "previewctl.controllers.constrained:KIND",
}


@dataclass(frozen=True, eq=False)
class Kind:
    """The declaration of a controller kind.

    Attributes
    ----------
    name : str
        The kind's name (``[design] kind = "name"``, a campaign's ``kind``).
    design : callable
        ``design(system, **bundle, **options) -> controller``.
    bundle : tuple of str
        The design-bundle keywords (:data:`BUNDLE`) the design function takes.
    options : tuple of Option
        Its other keywords: the one schema of the API, ``[design.options]``
        and a campaign's ``options`` table.
    types : tuple of type
        The classes of its designs and runtimes (:func:`kind_of`).
    owns : callable, optional
        ``owns(obj) -> bool`` where several kinds share a class (APC and MRAC
        share ``AdaptiveController``).
    runtime : callable, optional
        ``runtime(controller) -> RuntimeController``; default
        ``controller.runtime()``.
    kernel : callable, optional
        ``kernel(rt, plant, sig, choice) -> Kernel | None``: a faster kernel of
        the same loop (:mod:`previewctl.simulation.kernels`), or ``None`` for
        the plain loop; ``choice`` is :func:`~previewctl.simulate`'s ``kernel``
        (``"auto"``, ``"numpy"`` or ``"numba"``), and the answer must depend on
        the call only (the runtime, the plant, the signals' sizes, ``choice``).
        A hook of three arguments (the former ``kernel(rt, plant, sig)``) is
        called without ``choice``.
    radius : callable, optional
        ``radius(rt, plant) -> float | None``: the closed loop's spectral
        radius when it is known before the run.
    start : callable, optional
        ``start(rt, mode) -> runtime``: the law started as ``mode`` asks
        (``"rest"``); without it only the kind's own start exists.
    start_warning : callable, optional
        ``start_warning(rt, sig) -> bool``: the positional start acts on a
        moving first window (:class:`~previewctl.errors.PreviewStartWarning`).
    preview : callable, optional
        ``preview(controller) -> PreviewController | None``: the (initial)
        preview design, whose gains ``gains.json`` lists.
    preview_gains : callable, optional
        ``preview_gains(controller, K) -> (Kd (h+1, m, p), dt)``.
    describe : callable, optional
        ``describe(controller) -> str``: the head of the CLI's one-line description.
    to_dict : callable, optional
        ``to_dict(controller) -> dict``: the kind's part of ``gains.json``.
    figures : tuple of str
        Extra figures of ``previewctl simulate``: ``"gains"`` (the recorded
        adaptive gains), ``"preview_gains"`` (initial and adapted).
    batch : bool
        Laws that :func:`~previewctl.simulation.simulate_batch` runs many at
        once (a campaign's fast route): fixed linear laws
        (:class:`~previewctl.simulation.kernels.linear.LinearLaw`) unless the
        kind gives ``batch_kernel``.
    batch_kernel : callable, optional
        ``batch_kernel(designs, plants, sig, bound) -> BatchRun``: the kind's
        own kernel of many members at once (one design, or one per member; a
        :class:`~previewctl.simulation.PlantBatch`; the checked batch signals;
        the divergence bound), returning
        :class:`~previewctl.simulation.kernels.batch.BatchRun`; for a kind with
        ``batch=True`` whose law is not a fixed linear one (APC, MRAC).
    adaptive : bool
        The law learns while it runs (campaign task sizes).
    reads_state : bool
        The law reads ``x(k)`` (an estimator can stand in for it).
    wraps : bool
        The design function takes another design, not a system (the
        output-feedback kind: a design read through an estimator); a TOML
        file reaches it through its ``[estimator]`` table.
    takes_estimator : bool
        The design function takes ``estimator=`` (and ``x0_hat=``) itself and
        returns a controller that reads ``y`` only (the self-tuning
        controller from outputs): a TOML ``[estimator]`` table goes to it,
        not through the output-feedback kind.
    doc : str
        One line on the kind.
    """

    name: str
    design: Callable[..., Any]
    bundle: tuple[str, ...] = BUNDLE
    options: tuple[Option, ...] = ()
    types: tuple[type, ...] = ()
    owns: Callable[[Any], bool] | None = None
    runtime: Callable[[Any], Any] | None = None
    kernel: Callable[[Any, Any, Any, Any], Any] | None = None
    radius: Callable[[Any, Any], float | None] | None = None
    start: Callable[[Any, str], Any] | None = None
    start_warning: Callable[[Any, Any], bool] | None = None
    preview: Callable[[Any], Any] | None = None
    preview_gains: Callable[[Any, Any], tuple[Any, float | None]] | None = None
    describe: Callable[[Any], str] | None = None
    to_dict: Callable[[Any], dict[str, Any]] | None = None
    figures: tuple[str, ...] = ()
    batch: bool = False
    batch_kernel: Callable[[Any, Any, Any, float], Any] | None = None
    adaptive: bool = False
    reads_state: bool = True
    wraps: bool = False
    columns: tuple[Column, ...] = ()
    limits: Callable[[Any, int], Sequence[LimitSeries]] | None = None
    takes_estimator: bool = False
    doc: str = ""
    #: where it was loaded from (an import path), set by :func:`get`
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"Kind.name must be an identifier, got {self.name!r}")
        if not callable(self.design):
            raise TypeError(f"Kind.design must be callable, got {type(self.design).__name__}")
        bad = [b for b in self.bundle if b not in BUNDLE]
        if bad:
            raise ValueError(f"Kind.bundle: {bad[0]!r} is not a design-bundle keyword {BUNDLE}")
        names = [o.name for o in self.options]
        clash = sorted({n for n in names if names.count(n) > 1 or n in self.bundle})
        if clash:
            raise ValueError(f"Kind {self.name!r}: option {clash[0]!r} is given twice")
        cols = [c.name for c in self.columns]
        if any(not isinstance(c, Column) for c in self.columns) or len(set(cols)) != len(cols):
            raise ValueError(f"Kind {self.name!r}: columns must be distinct previewctl.kinds.Column objects")

    @property
    def keywords(self) -> tuple[str, ...]:
        """Every keyword of the design function the kind declares: the bundle's, then the options'."""
        return (*self.bundle, *(o.name for o in self.options))

    def option(self, name: str) -> Option:
        """The option ``name`` (``KeyError`` naming the kind's options otherwise)."""
        for o in self.options:
            if o.name == name:
                return o
        raise KeyError(f"kind {self.name!r} has no option {name!r}; it has: "
                       + ", ".join(o.name for o in self.options))

    def toml_options(self) -> tuple[str, ...]:
        """The options settable from a file (``[design.options]``)."""
        return tuple(o.name for o in self.options if o.toml)

    def parse_options(self, key: str, raw: Any) -> dict[str, Any]:
        """The ``[design.options]`` table ``raw`` checked into keyword values (messages name ``key``)."""
        from .._checks import table

        allowed = self.toml_options()
        table(key, raw, allowed, f"a {self.name} design's options")
        for o in self.options:
            if o.default is REQUIRED and o.name not in raw:
                raise ConfigError(f"{key}.{o.name}: required ({o.doc})")
        return {name: self.option(name).parse(f"{key}.{name}", value) for name, value in raw.items()}

    def owner(self, obj: Any) -> bool:
        """``obj`` (a design or a runtime) is of this kind."""
        if not isinstance(obj, self.types):
            return False
        return True if self.owns is None else bool(self.owns(obj))

    def make_runtime(self, controller: Any) -> Any:
        """A fresh runtime of ``controller`` (a design of this kind)."""
        if self.runtime is not None:
            return self.runtime(controller)
        return controller.runtime()


_REGISTRY: dict[str, Kind] = {}
_LOCK = threading.Lock()
_BUILTINS_LOADED = False


def register(kind: Kind, *, replace: bool = False) -> Kind:
    """Make ``kind`` known by its name.

    Parameters
    ----------
    kind : Kind
        The declaration.
    replace : bool
        Replace a kind of the same name (else a ``ValueError``; the built-in
        names are taken).

    Returns
    -------
    Kind
        ``kind`` itself.

    Examples
    --------
    >>> import numpy as np
    >>> from previewctl import kinds
    >>> def design_static(system, *, K):
    ...     return np.atleast_2d(np.asarray(K, dtype=float))
    >>> k = kinds.register(kinds.Kind("static_doc", design_static,  bundle=(),
    ...                               options=(kinds.Option.array("K", "the gain", kinds.REQUIRED),)))
    >>> kinds.get("static_doc") is k
    True
    >>> kinds.unregister("static_doc")
    """
    if not isinstance(kind, Kind):
        raise TypeError(f"register takes a previewctl.kinds.Kind, got {type(kind).__name__}")
    with _LOCK:
        old = _REGISTRY.get(kind.name)
        builtin = kind.name in BUILTIN
        if (old is not None and old is not kind and not replace) or (builtin and not replace):
            raise ValueError(f"a controller kind named {kind.name!r} is registered already; "
                             "choose another name, or pass replace=True")
        _REGISTRY[kind.name] = kind
    return kind


def unregister(name: str) -> None:
    """Forget the kind ``name`` (a user's; built-in kinds are loaded again on next use).

    Parameters
    ----------
    name : str

    Returns
    -------
    None

    Examples
    --------
    >>> from previewctl import kinds
    >>> kinds.unregister("no_such_kind")  # nothing to forget: no error
    """
    with _LOCK:
        _REGISTRY.pop(name, None)


def _load(path: str, key: str = "kind") -> Kind:
    obj = import_object(key, path)
    if not isinstance(obj, Kind):
        raise ConfigError(f"{key}: {path!r} is a {type(obj).__name__}, not a previewctl.kinds.Kind")
    if obj.source is None:
        object.__setattr__(obj, "source", path)
    return obj


def get(name: str, *, key: str = "kind") -> Kind:
    """The kind ``name``: a registered or built-in name, or an import path ``"package.module:KIND"``.

    An import path is imported (in this process: a CLI run or a Dask worker)
    and its kind registered under its own name.

    Parameters
    ----------
    name : str
        ``"preview"``, ``"apc"``, ``"mrac"``, ``"self_tuning"``, a registered
        name, or an import path.
    key : str
        What the error message names (a TOML key).

    Returns
    -------
    Kind

    Raises
    ------
    ConfigError
        An unknown name (with the closest known one), an import path that
        does not import or does not name a :class:`Kind`.

    Examples
    --------
    >>> from previewctl import kinds
    >>> kinds.get("preview").batch
    True
    >>> kinds.get("previw")
    Traceback (most recent call last):
    ...
    previewctl.errors.ConfigError: kind: unknown controller kind previw (did you mean preview?); the \
kinds are: apc, constrained, mrac, output_feedback, preview, self_tuning (or an import path \
"package.module:KIND")
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key}: expected a controller kind's name or an import path, got {name!r}")
    found = _REGISTRY.get(name)
    if found is not None:
        return found
    if name in BUILTIN:
        kind = _load(BUILTIN[name], key)
        with _LOCK:
            _REGISTRY.setdefault(kind.name, kind)
        return _REGISTRY[kind.name]
    if ":" in name:
        kind = _load(name, key)
        existing = _REGISTRY.get(kind.name)
        if existing is not None and existing is not kind:
            raise ConfigError(f"{key}: {name!r} declares kind {kind.name!r}, the name of another kind")
        return register(kind, replace=True)
    known = names()
    raise ConfigError(f"{key}: {unknown('controller kind ', name, known)}; the kinds are: "
                      f'{", ".join(known)} (or an import path "package.module:KIND")')


def names() -> tuple[str, ...]:
    """The names of the built-in and registered kinds, sorted.

    Returns
    -------
    tuple of str

    Examples
    --------
    >>> from previewctl import kinds
    >>> kinds.names()
    ('apc', 'constrained', 'mrac', 'output_feedback', 'preview', 'self_tuning')
    """
    return tuple(sorted(set(BUILTIN) | set(_REGISTRY)))


def _all() -> list[Kind]:
    global _BUILTINS_LOADED
    if not _BUILTINS_LOADED:
        for name in BUILTIN:
            get(name)
        _BUILTINS_LOADED = True
    return list(_REGISTRY.values())


def kind_of(obj: Any) -> Kind | None:
    """The kind of a design or a runtime, or ``None`` (a user's runtime of no registered kind).

    Parameters
    ----------
    obj : object
        A design (``PreviewController``, ``AdaptiveController``, ...) or a runtime.

    Returns
    -------
    Kind or None

    Examples
    --------
    >>> import previewctl as pc
    >>> ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
    >>> pc.kinds.kind_of(ctrl).name, pc.kinds.kind_of(object())
    ('preview', None)
    """
    for kind in _all():
        if kind.types and kind.owner(obj):
            return kind
    return None


def runtime_of(controller: Any) -> Any:
    """A fresh runtime for ``controller``: a design of a known kind, a design with ``runtime()``, or a
    runtime (returned as it is).

    Parameters
    ----------
    controller : object

    Returns
    -------
    RuntimeController

    Raises
    ------
    TypeError
        ``controller`` is none of these.

    Examples
    --------
    >>> import previewctl as pc
    >>> ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
    >>> type(pc.kinds.runtime_of(ctrl)).__name__
    'PreviewRuntime'
    """
    kind = kind_of(controller)
    if kind is not None and not _is_runtime(controller):
        return kind.make_runtime(controller)
    make = getattr(controller, "runtime", None)
    if callable(make) and not _is_runtime(controller):
        rt = make()
        if _is_runtime(rt):
            return rt
    if _is_runtime(controller):
        return controller
    raise TypeError(
        "controller must be a PreviewController or another design of a registered kind (previewctl.kinds), "
        "a RuntimeController (horizon, m, reset, step, record) or a design with a runtime() method; "
        f"got {type(controller).__name__}"
    )


def _is_runtime(obj: Any) -> bool:
    return all(hasattr(obj, a) for a in ("horizon", "m", "reset", "step", "record")) and callable(
        getattr(obj, "step", None))
