"""The adaptive closed loop of a linear plant in one call: :func:`simulate_adaptive_linear`.

It runs the loop of :mod:`previewctl.simulation` for a
:class:`~previewctl.DiscreteSystem` plant and an
:class:`~previewctl.adaptive.controller.AdaptiveController` (MRAC or APC):

.. math::

    u_c(k) &= K(k)\\, \\zeta(k), \\qquad u(k) = \\operatorname{sat}(u_c(k)),
    \\qquad u_p(k) = u(k) + w_u(k), \\\\
    x(k+1) &= A x(k) + B u_p(k) + E d(k) + w_x(k), \\qquad y(k) = C x(k) + D u_p(k),

the regressor ``zeta(k)`` built from the measured state ``x(k) + n_x(k)``,
the error sum of ``y_m(k) = C x(k) + D u_p(k-1) + n_y(k)`` and the windows
``r(k..k+h)``, ``d(k..k+h)`` (the last value held past the end), and the
gains moved by the laws of :mod:`previewctl.adaptive.laws`. The normalized
law (Goodwin & Sin 1984), before ``u(k)``, for ``k >= 1``:

.. math::

    \\epsilon(k) = E(k) - A_m E(k-1), \\qquad
    K(k) = K(k-1) - \\mu (\\bar B^T P \\bar B)^{-1} \\bar B^T P\\, \\epsilon(k)\\,
           \\frac{\\zeta(k-1)^T \\Gamma}{1 + \\zeta(k-1)^T \\Gamma \\zeta(k-1)};

the paper's eq (15), repaired, after it:

.. math::

    K(k+1) = K(k) - \\mu\\, \\bar B^T P A_m E(k)\\, \\zeta(k)^T \\Gamma;

either one followed by the leakage ``-sigma (K - K0)`` and the radial
projection onto ``tr((K - K0) Gamma^+ (K - K0)') <= M^2``; the dead zone
skips the gradient step while ``sqrt(eps' P eps / (1 + zeta' Gamma zeta))``
(normalized) or ``sqrt(E' P E)`` (paper) is not above it. ``E`` is the model
error of :mod:`previewctl.adaptive.error_models`: model following (12), the
nominal preview closed loop, or the ideal servo ``[y - r(k); x(k) - x(k-1)]``.
The records are those of :meth:`AdaptiveRuntime.record
<previewctl.adaptive.controller.AdaptiveRuntime.record>`: ``gains``, ``ePe``
and, with ideal gains, the Lyapunov function (24) and the check of (14).

Two implementations of the one algorithm, chosen by ``backend``:

``"numba"``
    A ``numba.njit(cache=True)`` kernel (:mod:`._compiled`): explicit
    loops, no allocation per step, no ``fastmath``. Its sums run in another
    order than numpy's BLAS calls, so it agrees with the plain loop to
    round-off (1e-14 of each signal's scale in the tests). numba is
    optional: ``pip install 'previewctl[fast]'``.
``"numpy"``
    The same steps as :class:`~previewctl.adaptive.controller.AdaptiveRuntime`
    writes them, one Python iteration per sample (:mod:`._numpy`); in
    practice it reproduces the plain loop bit for bit. ``"auto"`` (default)
    uses it when numba is not importable.

Where the loop itself amplifies round-off (eq (15) with a large ``Gamma`` on
its way to divergence, about 3x per sample) the last samples before the
blow-up differ between the two, as they would between two BLAS builds; the
step where the run is flagged and the reason are the same
(``tests/test_adaptive_fastloop.py``). Rates: ``docs/benchmarks.md``
(``benchmarks/bench_adaptive.py``).

Wiring into :func:`previewctl.simulate`, for a ``DiscreteSystem`` plant and
an ``AdaptiveController`` design: :func:`adaptive_trace` takes the checked
signals of ``simulation.signals.prepare`` and returns the fields of
``simulation.result.Trace``:

>>> trace = Trace(**adaptive_trace(plant, design, sig, bound))  # doctest: +SKIP

Examples
--------
>>> import numpy as np
>>> import previewctl as pc
>>> from previewctl.adaptive.kernels.loop import simulate_adaptive_linear
>>> servo = pc.models.servomechanism()
>>> apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)
>>> r = np.r_[np.zeros(25), np.ones(275)]
>>> out = simulate_adaptive_linear(servo, apc, r)
>>> out["gains"].shape, out["diverged_at"]
((300, 1, 13), None)
>>> ref = pc.simulate(servo, apc, r, fast=False)
>>> bool(np.abs(out["u"] - ref.u).max() < 1e-12 * np.abs(ref.u).max())
True
"""

from __future__ import annotations

from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from ..._validation import FloatArray
from ...options import Backend, check_option, choices
from ...simulation.kernels import numba_installed
from ...simulation.signals import Exogenous, check_bound, prepare, resolve_bound
from ...system import DiscreteSystem
from . import _numpy
from ._data import (
    B_DW,
    B_R0,
    B_RW,
    B_S,
    B_X,
    MODELS,
    REASONS,
    LawData,
    PlantData,
    Records,
    SignalData,
)

__all__ = ["BACKENDS", "HAVE_NUMBA", "Backend", "adaptive_trace", "simulate_adaptive_linear"]

BACKENDS: tuple[str, ...] = choices(Backend)
#: True when numba is importable: ``backend="auto"`` then runs the compiled kernel.
HAVE_NUMBA: bool = numba_installed()


# -- setting up ---------------------------------------------------------------------------------
def _c(a: Any, dtype: Any = float) -> FloatArray:
    """A fresh writable C-contiguous copy: one numba signature for every call."""
    return np.array(a, dtype=dtype, order="C", copy=True)


@runtime_checkable
class AdaptiveLaw(Protocol):
    """What this kernel reads of a direct adaptive design (the ``"apc"`` and ``"mrac"`` kinds'
    :class:`~previewctl.AdaptiveController`): the law, the gain blocks, the error model's matrices."""

    @property
    def kind(self) -> str: ...
    @property
    def system(self) -> DiscreteSystem: ...
    @property
    def horizon(self) -> int: ...
    @property
    def law(self) -> Any: ...
    @property
    def blocks(self) -> Any: ...
    @property
    def K0(self) -> FloatArray: ...
    @property
    def P(self) -> FloatArray: ...
    @property
    def B_bar(self) -> FloatArray: ...
    @property
    def A_m(self) -> FloatArray: ...
    @property
    def A_ref(self) -> Any: ...
    @property
    def B_ref(self) -> Any: ...
    @property
    def lyapunov_Q(self) -> Any: ...
    @property
    def error_model(self) -> Any: ...
    @property
    def ideal_gains(self) -> Any: ...
    @property
    def integral(self) -> Any: ...
    @property
    def regressor_size(self) -> int: ...


def _is_diagonal(M: FloatArray) -> bool:
    return bool(np.array_equal(np.diag(np.diag(M)), M))


def _check_fit(plant: DiscreteSystem, design: AdaptiveLaw) -> int:
    """The sizes the runtime's checks would reject, up front; returns the design's ``l``."""
    if not isinstance(plant, DiscreteSystem):
        raise TypeError(f"plant must be a DiscreteSystem, got {type(plant).__name__}")
    if not isinstance(design, AdaptiveLaw):
        raise TypeError(f"design must be an AdaptiveController (an APC or MRAC design), got "
                        f"{type(design).__name__}")
    sysm = design.system
    if (plant.n, plant.m, plant.p) != (sysm.n, sysm.m, sysm.p):
        raise ValueError(
            f"plant sizes (n, m, p) = {(plant.n, plant.m, plant.p)} differ from the design's "
            f"{(sysm.n, sysm.m, sysm.p)}"
        )
    ld = 0
    for name, i, j in design.blocks:
        if name == "d":
            ld = (j - i) // (design.horizon + 1)
    if ld and ld != plant.l:
        raise ValueError(
            f"the design previews l = {ld} disturbances, the plant has {plant.l}: "
            "the controller needs the window d(k..k+h) of the plant's disturbance"
        )
    return ld


def law_data(design: AdaptiveLaw, ld: int, bound: float, stride: int, record_gains: bool) -> LawData:
    """The design's part of the kernel's data (a frozen :class:`LawData`)."""
    law = design.law
    sysm = design.system
    Gam = _c(law.Gamma)
    assert law.Gamma_pinv is not None
    Gp = _c(law.Gamma_pinv)
    # the adapted span: Gamma (and so every gain update) is zero outside lo:hi
    moving = np.flatnonzero(np.any(Gam != 0.0, axis=0))
    lo, hi = (int(moving[0]), int(moving[-1]) + 1) if moving.size else (0, 0)
    P, Bb = design.P, design.B_bar
    BtP = Bb.T @ P
    # normalized: (Bbar'P Bbar)^-1 Bbar'P ; paper: Bbar' P A_m   (as AdaptiveRuntime)
    M_dir = np.linalg.solve(BtP @ Bb, BtP) if law.kind == "normalized" else BtP @ design.A_m
    codes = {"x": B_X, "s": B_S, "r": B_R0 if design.kind == "mrac" else B_RW, "d": B_DW}
    blocks = np.array([[codes[b], i, j] for b, i, j in design.blocks], dtype=np.int64)
    n, m, nz = sysm.n, sysm.m, design.regressor_size
    model = MODELS[design.error_model]
    ideal = design.ideal_gains is not None
    empty = np.zeros((0, 0))
    A_ref, B_ref = (design.A_ref, design.B_ref) if model == 0 else (empty, empty)
    # the model's state: x_m (model following, nominal) or x(k-1) (tracking), of the plant's size
    Ad, Bd, Cd, Ed = (np.zeros((n, n)), empty, empty, empty)
    if model == 1:
        Ad, Bd, Cd, Ed = sysm.A, sysm.B, sysm.C, sysm.E
    return LawData(
        K0=_c(design.K0), K_ideal=_c(design.ideal_gains if ideal else np.zeros((m, nz))),
        Gam=Gam, gam_d=_c(np.diag(Gam)), Gp=Gp, gp_d=_c(np.diag(Gp)), A_m=_c(design.A_m), M_dir=_c(M_dir),
        P=_c(P), Q_l=_c(design.lyapunov_Q), A_ref=_c(A_ref), B_ref=_c(B_ref), Ad=_c(Ad), Bd=_c(Bd),
        Cd=_c(Cd), Ed=_c(Ed), blocks=blocks,
        model=int(model), normalized=law.kind == "normalized", active=bool(law.active),
        integral=bool(design.integral), proj=law.projection is not None, ideal=ideal,
        gdiag=_is_diagonal(Gam), gpdiag=_is_diagonal(Gp), ld=int(ld), h1=design.horizon + 1,
        stride=int(stride), rec_g=bool(record_gains), lo=lo, hi=hi,
        mu=float(law.step), radius=float(law.projection or 0.0), sigma=float(law.sigma),
        dead=float(law.dead_zone), bound=float(bound),
    )


def _backend(backend: str) -> bool:
    """True for the compiled kernel."""
    check_option("backend", backend, Backend)
    if backend == "numba" and not HAVE_NUMBA:
        raise ImportError("backend='numba' needs numba: pip install 'previewctl[fast]'")
    return backend == "numba" or (backend == "auto" and HAVE_NUMBA)


def _check_stride(record_gains: Any, gain_stride: Any) -> int:
    if isinstance(gain_stride, bool) or not isinstance(gain_stride, (int, np.integer)) or gain_stride < 1:
        raise ValueError(f"gain_stride must be a positive integer, got {gain_stride!r}")
    if not isinstance(record_gains, (bool, np.bool_)):
        raise ValueError(f"record_gains must be True or False, got {record_gains!r}")
    return int(gain_stride)


def adaptive_trace(
    plant: DiscreteSystem,
    design: AdaptiveLaw,
    sig: Any,
    divergence_bound: float = 1e8,
    *,
    record_gains: bool = True,
    gain_stride: int = 1,
    backend: Backend = "auto",
) -> dict[str, Any]:
    """The closed loop on checked, expanded signals: the fields of the plain loop's trace.

    Parameters
    ----------
    plant : DiscreteSystem
    design : AdaptiveController
        From :func:`~previewctl.design_mrac` or :func:`~previewctl.design_apc`
        (optionally ``.with_plant(...)``); the gains start from ``K0``.
    sig : previewctl.simulation.signals.Signals
        Or any object with its attributes: ``x0`` (n,), ``r_pad``
        (>= N + h, p) and ``d_pad`` (>= N + h, l) held past the end,
        ``noise_y`` (N, p), ``noise_x`` (N, n), ``w_u`` (N, m), ``w_x``
        (N, n), ``u_lo``, ``u_hi`` (m,); ``N`` is the row count of ``noise_y``.
    divergence_bound : float
        The run stops at the first ``k`` with a non-finite or
        ``max |x(k)| > bound`` state, a non-finite ``u`` or ``y``.
    record_gains : bool
        Record ``K(k)``; ``False`` saves ``N m nz`` floats (long runs, h = 320).
    gain_stride : int
        Record ``K(k)`` every ``gain_stride`` samples: ``gains[i] = K(i * gain_stride)``.
    backend : {"auto", "numba", "numpy"}
        ``"auto"``: the compiled kernel when numba is importable, else numpy.

    Returns
    -------
    dict
        ``x, u, y, y_measured`` (rows ``0..k_end-1``), ``extra`` with ``ePe``,
        ``gains`` (``ceil(k_end / gain_stride)`` rows of (m, nz), unless
        ``record_gains=False``) and, with ideal gains, ``lyapunov``,
        ``lyapunov_parameter``, ``condition14_ok``; ``diverged_at`` (``None``
        or the step ``k_end``) and ``reason``.
    """
    compiled = _backend(backend)
    stride = _check_stride(record_gains, gain_stride)
    ld = _check_fit(plant, design)
    bound = float(divergence_bound)
    if not bound > 0.0:
        raise ValueError(f"divergence_bound must be a positive number, got {divergence_bound!r}")
    N = int(np.shape(sig.noise_y)[0])
    n, m, p, h = plant.n, plant.m, plant.p, design.horizon
    _check_signals(sig, N, (n, m, p, plant.l), h)
    law = law_data(design, ld, bound, stride, record_gains)
    nz = design.regressor_size
    X, U, Y, YM = np.zeros((N, n)), np.zeros((N, m)), np.zeros((N, p)), np.zeros((N, p))
    G = np.zeros((-(-N // stride) if record_gains else 0, m, nz))
    EPE, LYAP, LYAPP, COND = np.zeros(N), np.zeros(N), np.zeros(N), np.zeros(N)
    r_pad, d_pad = _c(sig.r_pad), _c(sig.d_pad)
    plant_data = PlantData(_c(plant.A), _c(plant.B), _c(plant.C), _c(plant.D), _c(plant.E))
    sig_data = SignalData(
        _c(sig.x0), r_pad, d_pad, r_pad.reshape(-1), d_pad.reshape(-1), _c(sig.noise_y), _c(sig.noise_x),
        _c(sig.w_u), _c(sig.w_x), _c(sig.u_lo), _c(sig.u_hi),
    )
    rec = Records(X, U, Y, YM, G.reshape(G.shape[0], m * nz), EPE, LYAP, LYAPP, COND)
    if compiled:
        from . import _compiled  # imports numba: only on the compiled route

        stop, code = _compiled.loop(plant_data, sig_data, law, rec)
    else:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            stop, code = _numpy.loop(plant_data, sig_data, law, rec)
    ideal = law.ideal
    k_end = N if stop < 0 else int(stop)
    extra: dict[str, FloatArray] = {"ePe": EPE[:k_end]}
    if record_gains:
        extra["gains"] = G[: -(-k_end // stride)]
    if ideal:
        extra.update(lyapunov=LYAP[:k_end], lyapunov_parameter=LYAPP[:k_end], condition14_ok=COND[:k_end])
    return {
        "x": X[:k_end], "u": U[:k_end], "y": Y[:k_end], "y_measured": YM[:k_end], "extra": extra,
        "diverged_at": None if stop < 0 else int(stop), "reason": REASONS[int(code)].format(bound=bound),
    }


def _check_signals(sig: Any, N: int, sizes: tuple[int, int, int, int], h: int) -> None:
    n, m, p, l = sizes
    shapes = {
        "x0": (n,), "r_pad": (N + h, p), "d_pad": (N + h, l), "noise_y": (N, p), "noise_x": (N, n),
        "w_u": (N, m), "w_x": (N, n), "u_lo": (m,), "u_hi": (m,),
    }
    for name, shape in shapes.items():
        got = np.shape(getattr(sig, name))
        padded = name in ("r_pad", "d_pad") and len(got) == 2 and got[0] >= shape[0] and got[1] == shape[1]
        if got != shape and not padded:
            raise ValueError(f"sig.{name} must have shape {shape}, got {got}")


def simulate_adaptive_linear(
    plant: DiscreteSystem,
    design: AdaptiveLaw,
    reference: Any,
    *,
    steps: int | None = None,
    x0: Any = None,
    disturbance: Any = None,
    noise: Any = None,
    state_noise: Any = None,
    input_disturbance: Any = None,
    state_disturbance: Any = None,
    u_min: Any = None,
    u_max: Any = None,
    divergence_bound: float | Literal["auto"] = "auto",
    record_gains: bool = True,
    gain_stride: int = 1,
    backend: Backend = "auto",
) -> dict[str, Any]:
    """Simulate ``plant`` under the adaptive ``design``: :func:`previewctl.simulate`'s loop, compiled.

    The arguments up to ``divergence_bound`` are those of
    :func:`previewctl.simulate`, checked and expanded by the same helpers;
    the numbers are those of ``simulate(plant, design, reference, fast=False)``
    to round-off.

    Parameters
    ----------
    plant : DiscreteSystem
    design : AdaptiveController
    reference : array_like, (N,) or (N, p)
    steps, x0, disturbance, noise, state_noise, input_disturbance, state_disturbance, u_min, u_max
        As in :func:`previewctl.simulate` (``noise`` and ``state_noise`` may be
        a :class:`~previewctl.NoiseSpec`).
    divergence_bound : "auto" or float
        As in :func:`previewctl.simulate`. A diverging run is not an error
        here: the arrays stop before the step ``diverged_at``.
    record_gains, gain_stride, backend
        See :func:`adaptive_trace`.

    Returns
    -------
    dict
        ``t, x, y, u, r, e, y_measured, d`` (rows ``0..k_end-1``), the records
        ``gains, ePe`` (and ``lyapunov, lyapunov_parameter, condition14_ok``
        with ideal gains), ``diverged_at`` (``None`` or the step) and
        ``reason``.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl.adaptive import simulate_adaptive_linear
    >>> servo = pc.models.servomechanism()
    >>> apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)
    >>> out = simulate_adaptive_linear(servo, apc, np.r_[np.zeros(25), np.ones(275)], backend="numpy")
    >>> out["gains"].shape, out["diverged_at"]
    ((300, 1, 13), None)
    """
    exo = Exogenous.of(locals())  # the exogenous keywords, one bundle
    # simulate's own checks
    bound = check_bound(divergence_bound)
    if not isinstance(plant, DiscreteSystem):
        raise TypeError(f"plant must be a DiscreteSystem, got {type(plant).__name__}")
    sig = prepare((plant.n, plant.m, plant.p, plant.l), design.horizon, reference, exo)
    trace = adaptive_trace(
        plant, design, sig, resolve_bound(bound, sig), record_gains=record_gains, gain_stride=gain_stride,
        backend=backend,
    )
    k = trace["x"].shape[0]
    out: dict[str, Any] = {
        "t": np.arange(k) * plant.dt, "x": trace["x"], "y": trace["y"], "u": trace["u"], "r": sig.r[:k],
        "e": trace["y"] - sig.r[:k], "y_measured": trace["y_measured"], "d": sig.d[:k],
    }
    out.update(trace["extra"])
    out.update(diverged_at=trace["diverged_at"], reason=trace["reason"])
    return out
