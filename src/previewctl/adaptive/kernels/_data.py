"""The codes and data records of the adaptive closed loop's kernels (no numba here).

:mod:`previewctl.adaptive.kernels._compiled` (numba), :mod:`._numpy` and :mod:`.batch` take
the same records; they live here so that the numpy and batched routes, and the processes
that only run them (a campaign's worker), do not import numba to read a constant.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from ..._validation import FloatArray

__all__ = ["B_DW", "B_R0", "B_RW", "B_S", "B_X", "MODELS", "REASONS", "LawData", "PlantData", "Records",
           "SignalData"]


# codes shared by the two implementations
MODELS = {"model": 0, "nominal": 1, "tracking": 2}
B_X, B_S, B_R0, B_RW, B_DW = 0, 1, 2, 3, 4  # regressor blocks: x, s, r(k) (MRAC), r(k..k+h), d(k..k+h)
REASONS = (
    "",
    "the state is not finite",
    "|x| exceeded divergence_bound = {bound:g}",
    "the controller returned a non-finite u",
    "the output is not finite",
)


# -- the kernel's data: frozen records of arrays and scalars (numba passes them as one struct) --
class PlantData(NamedTuple):
    """The plant ``x+ = A x + B u_p + E d + w_x``, ``y = C x + D u_p``."""

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    E: FloatArray


class SignalData(NamedTuple):
    """x(0), r and d held past the end (and flattened sample by sample), noises, disturbances, limits."""

    x0: FloatArray
    r_pad: FloatArray
    d_pad: FloatArray
    r_flat: FloatArray
    d_flat: FloatArray
    noise_y: FloatArray
    noise_x: FloatArray
    w_u: FloatArray
    w_x: FloatArray
    u_lo: FloatArray
    u_hi: FloatArray


class LawData(NamedTuple):
    """The adaptive law: gains, Gamma and Gamma^+ (with their diagonals), the error model, the options."""

    K0: FloatArray
    K_ideal: FloatArray
    Gam: FloatArray
    gam_d: FloatArray
    Gp: FloatArray
    gp_d: FloatArray
    A_m: FloatArray
    M_dir: FloatArray
    P: FloatArray
    Q_l: FloatArray
    A_ref: FloatArray
    B_ref: FloatArray
    Ad: FloatArray
    Bd: FloatArray
    Cd: FloatArray
    Ed: FloatArray
    blocks: Any  # (nb, 3) int64: [block code, start, stop] of the regressor
    model: int  # MODELS
    normalized: bool
    active: bool
    integral: bool
    proj: bool
    ideal: bool
    gdiag: bool  # Gamma diagonal: use gam_d
    gpdiag: bool  # Gamma^+ diagonal: use gp_d
    ld: int  # previewed disturbances
    h1: int  # h + 1
    stride: int  # record K(k) every stride samples
    rec_g: bool
    lo: int  # the adapted span lo:hi of the regressor
    hi: int
    mu: float
    radius: float
    sigma: float
    dead: float
    bound: float  # divergence bound on |x|


class Records(NamedTuple):
    """The outputs, filled row by row: x, u, y, y_m, K(k) (flattened), E'PE, (24) and the check of (14)."""

    X: FloatArray
    U: FloatArray
    Y: FloatArray
    YM: FloatArray
    G: FloatArray
    EPE: FloatArray
    LYAP: FloatArray
    LYAPP: FloatArray
    COND: FloatArray
