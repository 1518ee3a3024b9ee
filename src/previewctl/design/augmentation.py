"""Preview augmentation with the delay line, paper eqs (3)-(6).

A preview design problem is held in *core + delay line* form. The core has
state ``X`` (the plant state ``x`` in the plain form, ``[e; dx]`` in the
integral form), control ``v`` (``u``, or ``du`` in the integral form) and is
driven by the first sample ``s_0`` of the previewed signal:

.. math::

    X(k+1) = \\Phi X(k) + G v(k) + \\Psi s(k), \\qquad
    z(k) = C_z X(k) + D_z v(k) + H_s s(k).

The delay line (eqs (3)-(4)) holds the ``L`` known samples
``s(k), ..., s(k+L-1)``; the new sample ``w(k) = s(k+L)`` enters at its end.
Stacking ``xi = [X; s(k); ...; s(k+L-1)]`` gives the augmented system of
eq (6):

.. math::

    \\xi(k+1) = F \\xi(k) + G_a v(k) + \\bar L w(k), \\qquad z(k) = H \\xi(k) + D_z v(k).

The two forms
-------------
``form="plain"`` (Takaba 2003, the paper's eq (6)): ``X = x``,
``s(k) = r(k)`` (and ``d(k)`` when the disturbance is previewed), ``L = h+1``,

    z = [Q^1/2 (C x + D u - r(k)); R^1/2 u; Qx^1/2 x].

``form="integral"`` (Katayama, Ohki, Inoue, Kato 1985, the error system):
``X = [e; dx]`` with ``e = y - r`` and ``dx(k) = x(k) - x(k-1)``,
``v = du``, ``s(k) = dr(k+1)`` (and ``dd(k)``), ``L = h``,

    e(k+1)  = e(k) + C A dx(k) + C B du(k) + C E dd(k) - dr(k+1)
    dx(k+1) = A dx(k) + B du(k) + E dd(k)
    z = [Q^1/2 e; R^1/2 du; Qx^1/2 dx].

In the integral form the previewed disturbance increments used are
``dd(k), ..., dd(k+h-1)``: the delay line is shared with ``dr(k+1..k+h)``,
so the last known increment ``dd(k+h)`` is not used (a documented,
conservative choice; see ``docs/design.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray, sqrt_psd, weight_matrix
from ..errors import DesignError
from ..options import Form, check_option
from ..system import DiscreteSystem

__all__ = ["AugmentedSystem", "Form", "PreviewProblem", "build_problem"]



@dataclass(frozen=True, eq=False)
class AugmentedSystem:
    """The augmented system (6): ``xi+ = F xi + G v + Lbar w``, ``z = H xi + D v``."""

    F: FloatArray
    G: FloatArray
    Lbar: FloatArray
    H: FloatArray
    D: FloatArray
    Dw: FloatArray
    """Feedthrough of ``w`` into ``z`` (non-zero only when ``L = 0``)."""


@dataclass(frozen=True, eq=False)
class PreviewProblem:
    """A preview design problem in core + delay-line form.

    Attributes
    ----------
    system : DiscreteSystem
        The design model.
    form : {"plain", "integral"}
    horizon : int
        The preview length ``h`` of assumption H3.
    Q, R, Qx : ndarray
        Weights of the tracking error (p x p), of the control or its
        increment (m x m) and of the state or its increment (n x n).
    preview_disturbance : bool
        Whether the disturbance ``d`` (through ``E``) is previewed too.
    Phi, G, Psi, Cz, Dz, Hs : ndarray
        The core matrices (see the module docstring).
    L : int
        Length of the delay line, in samples of ``s``.
    """

    system: DiscreteSystem
    form: Form
    horizon: int
    Q: FloatArray
    R: FloatArray
    Qx: FloatArray
    preview_disturbance: bool
    Phi: FloatArray
    G: FloatArray
    Psi: FloatArray
    Cz: FloatArray
    Dz: FloatArray
    Hs: FloatArray
    L: int

    @property
    def N0(self) -> int:
        """Order of the core."""
        return int(self.Phi.shape[0])

    @property
    def q(self) -> int:
        """Size of one previewed sample ``s``: ``p`` (+ ``l`` with disturbance preview)."""
        return int(self.Psi.shape[1])

    @property
    def m(self) -> int:
        return int(self.G.shape[1])

    def augmented(self) -> AugmentedSystem:
        """Form the augmented system of eq (6) explicitly (size ``N0 + L q``).

        Only the reference route (``method="augmented"``) needs it; the
        structured route never builds it.
        """
        N0, q, L, m = self.N0, self.q, self.L, self.m
        nz = self.Cz.shape[0]
        N = N0 + L * q
        F = np.zeros((N, N))
        F[:N0, :N0] = self.Phi
        G = np.zeros((N, m))
        G[:N0] = self.G
        H = np.zeros((nz, N))
        H[:, :N0] = self.Cz
        if L == 0:
            return AugmentedSystem(F, G, self.Psi.copy(), H, self.Dz.copy(), self.Hs.copy())
        # the first sample of the delay line drives the core, eq (6)
        F[:N0, N0 : N0 + q] = self.Psi
        H[:, N0 : N0 + q] = self.Hs
        # the shift of the delay line, A_d of eq (4)
        for j in range(L - 1):
            F[N0 + j * q : N0 + (j + 1) * q, N0 + (j + 1) * q : N0 + (j + 2) * q] = np.eye(q)
        # B_d of eq (4): the new sample enters at the end
        Lbar = np.zeros((N, q))
        Lbar[N0 + (L - 1) * q :] = np.eye(q)
        return AugmentedSystem(F, G, Lbar, H, self.Dz.copy(), np.zeros((nz, q)))


#: the largest ratio of the state/output weights to the input weight a design accepts. The
#: Riccati solution grows like that ratio and the checks square it; 1e100 keeps both far inside
#: double precision (1e308) while no physical problem comes near it (a common factor of Q, R and
#: Qx changes nothing and is divided out: only the ratio counts).
WEIGHT_RATIO_MAX = 1e100


def weight_scales(Q: FloatArray, R: FloatArray, Qx: FloatArray) -> tuple[str, float, float]:
    """``(name, big, r)``: the weight (``"Q"`` or ``"Qx"``) with the largest entry, that entry and ``R``'s.

    Their ratio ``big / r`` is what a common factor of the weights leaves unchanged.
    """
    q = float(np.abs(Q).max()) if Q.size else 0.0
    qx = float(np.abs(Qx).max()) if Qx.size else 0.0
    r = float(np.abs(R).max()) if R.size else 1.0
    return ("Q", q, r) if q >= qx else ("Qx", qx, r)


def _check_weight_ratio(Q: FloatArray, R: FloatArray, Qx: FloatArray) -> None:
    """Refuse weights whose ratio ``max(||Q||, ||Qx||) / ||R||`` is past :data:`WEIGHT_RATIO_MAX`."""
    name, big, r = weight_scales(Q, R, Qx)
    if r > 0.0 and big / r > WEIGHT_RATIO_MAX:
        raise DesignError(
            f"the largest entry of {name} ({big:.3g}) is more than {WEIGHT_RATIO_MAX:.0e} times R's "
            f"({r:.3g}): that ratio overflows the design's arithmetic (the Riccati solution grows like "
            "it); bring the weights closer (a common factor of Q, R and Qx changes nothing)")


def build_problem(
    system: DiscreteSystem,
    *,
    Q: object,
    R: object,
    horizon: int,
    form: Form,
    Qx: object = None,
    preview_disturbance: bool = False,
) -> PreviewProblem:
    """Validate the weights and build the core + delay line of ``form``."""
    check_option("form", form, Form)
    n, m, p, l = system.n, system.m, system.p, system.l
    Qm = weight_matrix("Q", Q, p, definite=False)
    Rm = weight_matrix("R", R, m, definite=True)
    Qxm = np.zeros((n, n)) if Qx is None else weight_matrix("Qx", Qx, n, definite=False)
    _check_weight_ratio(Qm, Rm, Qxm)
    if preview_disturbance and l == 0:
        raise DesignError("preview_disturbance=True needs a disturbance input: the system has no E")
    A, B, C, D, E = system.A, system.B, system.C, system.D, system.E
    Eu = E if preview_disturbance else np.zeros((n, 0))
    lq = Eu.shape[1]
    sq, sr, sx = sqrt_psd(Qm), sqrt_psd(Rm), sqrt_psd(Qxm)
    use_qx = bool(np.any(Qxm != 0.0))

    if form == "plain":
        # xi = [x; r(k..k+h) (; d(k..k+h))], z = [Q^1/2 (Cx + Du - r); R^1/2 u; Qx^1/2 x]
        Phi, G = A.copy(), B.copy()
        Psi = np.hstack([np.zeros((n, p)), Eu])
        Cz = np.vstack([sq @ C, np.zeros((m, n))] + ([sx] if use_qx else []))
        Dz = np.vstack([sq @ D, sr] + ([np.zeros((n, m))] if use_qx else []))
        Hs = np.vstack(
            [np.hstack([-sq, np.zeros((p, lq))]), np.zeros((m, p + lq))]
            + ([np.zeros((n, p + lq))] if use_qx else [])
        )
        L = horizon + 1
    else:
        if np.any(D != 0.0):
            raise DesignError(
                "the integral form needs a strictly proper plant (D = 0): the error e(k+1) "
                "would depend on du(k+1); use form='plain' or absorb D into the model"
            )
        # X = [e; dx], v = du, s(k) = [dr(k+1) (; dd(k))]
        Phi = np.block([[np.eye(p), C @ A], [np.zeros((n, p)), A]])
        G = np.vstack([C @ B, B])
        Psi = np.block([[-np.eye(p), C @ Eu], [np.zeros((n, p)), Eu]])
        Cz = np.vstack(
            [np.hstack([sq, np.zeros((p, n))]), np.zeros((m, p + n))]
            + ([np.hstack([np.zeros((n, p)), sx])] if use_qx else [])
        )
        Dz = np.vstack([np.zeros((p, m)), sr] + ([np.zeros((n, m))] if use_qx else []))
        Hs = np.zeros((Cz.shape[0], p + lq))
        L = horizon
    return PreviewProblem(
        system=system,
        form=form,
        horizon=horizon,
        Q=Qm,
        R=Rm,
        Qx=Qxm,
        preview_disturbance=preview_disturbance,
        Phi=Phi,
        G=G,
        Psi=Psi,
        Cz=Cz,
        Dz=Dz,
        Hs=Hs,
        L=L,
    )
