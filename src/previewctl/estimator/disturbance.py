r"""Offset-free estimation: :func:`with_disturbance_states`.

A constant unmeasured disturbance, or a model error that acts like one, leaves
a steady offset under a state-feedback law fed by a Kalman filter on the
nominal model. Modelled as constant states ``d_s`` (random walks
``d_s(k+1) = d_s(k) + w_d(k)``) entering through ``B_d`` and ``C_d``,

.. math::

    \begin{bmatrix} x \\ d_s \end{bmatrix}(k+1) =
    \begin{bmatrix} A & B_d \\ 0 & I \end{bmatrix}
    \begin{bmatrix} x \\ d_s \end{bmatrix}(k) + \begin{bmatrix} B \\ 0 \end{bmatrix} u(k), \qquad
    y(k) = \begin{bmatrix} C & C_d \end{bmatrix} \begin{bmatrix} x \\ d_s \end{bmatrix}(k) + D u(k),  \tag{K9}

they are estimated with the state, and a law that cancels the estimated
``d_s`` removes the offset (Pannocchia & Rawlings 2003; Maeder, Borrelli &
Morari 2009). An *input* disturbance adds to chosen inputs
(``B_d = B[:, j]``, ``C_d = D[:, j]``); an *output* disturbance to chosen
outputs (``B_d = 0``, ``C_d = I[:, j]``).

The augmented pair is detectable if and only if ``(C, A)`` is detectable and

.. math::

    \operatorname{rank} \begin{bmatrix} A - I & B_d \\ C & C_d \end{bmatrix} = n + n_d  \tag{K10}

(Pannocchia & Rawlings 2003, Lemma 1): so at most ``p`` disturbance states, and
none a constant the outputs cannot tell from a state at rest (an input
disturbance on a plant with a transmission zero at ``z = 1``, an output
disturbance beside an integrator that already sits on that output).

G. Pannocchia and J. B. Rawlings, "Disturbance models for offset-free model-predictive
control", AIChE Journal 49(2), 2003.
U. Maeder, F. Borrelli and M. Morari, "Linear offset-free model predictive control",
Automatica 45(10), 2009.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .._docs import accepts_models
from .._validation import FloatArray
from ..design.assumptions import RANK_TOL, _balance
from ..errors import EstimatorDesignError, ShapeError
from ..interop import as_system
from ..options import DisturbanceEntry, check_option
from ..system import DiscreteSystem
from ._checks import require_detectable

__all__ = ["with_disturbance_states"]


def _channels(channels: Any, size: int, what: str) -> list[int]:
    if channels is None:
        return list(range(size))
    if isinstance(channels, (int, np.integer)) and not isinstance(channels, bool):
        channels = [channels]
    if isinstance(channels, (str, bytes)) or not isinstance(channels, (Sequence, np.ndarray)):
        raise ShapeError(f"channels must be a sequence of {what} indices (0 .. {size - 1}), got {channels!r}")
    out: list[int] = []
    for c in channels:
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or not 0 <= int(c) < size:
            raise ShapeError(f"channels must hold {what} indices 0 .. {size - 1}, got {c!r}")
        if int(c) in out:
            raise ShapeError(f"channels lists {what} {int(c)} twice")
        out.append(int(c))
    if not out:
        raise ShapeError("channels is empty: give at least one channel, or use the model as it is")
    return out


def _rank_at_one(A: FloatArray, Bd: FloatArray, C: FloatArray, Cd: FloatArray) -> tuple[int, float]:
    """The rank of ``[[A - I, Bd], [C, Cd]]`` (K10), as the PBH test at ``z = 1`` of the augmented pair.

    The augmented ``A_a = [[A, Bd], [0, I]]`` has ``z = 1`` as an eigenvalue, and
    ``[A_a - I; C_a]`` is ``[[A - I, Bd], [0, 0], [C, Cd]]``: balanced as the
    detectability tests are (no units), its singular values above
    ``RANK_TOL`` times the balanced norm count the rank.
    """
    n, nd = A.shape[0], Bd.shape[1]
    Aa = np.block([[A, Bd], [np.zeros((nd, n)), np.eye(nd)]])
    Ca = np.hstack([C, Cd])
    bal = _balance(Aa, np.zeros((n + nd, 0)), Ca)
    best = (-1, 0.0)
    # the rank is invariant under the balancing's scaling, its numerical estimate is not: balancing can
    # shrink a weak coupling (a disturbance column against a fast state) to round-off, and no balancing can
    # leave the rows badly scaled; either matrix showing full rank at RANK_TOL shows it
    for M, nu in ((np.vstack([bal.A - np.eye(n + nd), bal.C]), bal.nu),
                  (np.vstack([Aa - np.eye(n + nd), Ca]), None)):
        s = np.linalg.svd(M, compute_uv=False)
        scale = float(s.max(initial=0.0)) if nu is None else nu
        scale = scale or 1.0
        cand = (int((s > RANK_TOL * scale).sum()), float(s.min() / scale))
        best = max(best, cand)
    return best


@accepts_models
def with_disturbance_states(
    system: Any,
    *,
    where: DisturbanceEntry = "input",
    channels: Sequence[int] | None = None,
) -> DiscreteSystem:
    r"""The model augmented with constant disturbance states, eq (K9), for an offset-free estimator.

    The ``n_d`` new states come last: ``x_a = [x; d_s]``. A Kalman filter
    designed on the result (:func:`~previewctl.design_kalman`) estimates them;
    give them process noise (their random-walk variance, the last ``n_d``
    diagonal entries of ``W``), or the filter's Riccati equation has no
    stabilizing solution (their eigenvalue ``z = 1`` would get no noise, an
    :class:`~previewctl.errors.EstimatorDesignError` says so).

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The plant model:
        {accepted models}
    where : {"input", "output"}
        ``"input"``: each disturbance adds to an input (``B_d = B[:, j]``,
        ``C_d = D[:, j]``), the usual model of an unknown load or an actuator
        offset. ``"output"``: to an output (``B_d = 0``, ``C_d = I[:, j]``), a
        sensor offset or a step at the output.
    channels : sequence of int, optional
        The inputs (``"input"``) or outputs (``"output"``) that get a
        disturbance; all of them when omitted.

    Returns
    -------
    DiscreteSystem
        ``A_a = [[A, B_d], [0, I]]``, ``B_a = [B; 0]``, ``C_a = [C, C_d]``,
        ``D``, ``E_a = [E; 0]``; the input and output names and units kept,
        the new states named ``d_<channel>`` when the states are named.

    Raises
    ------
    ShapeError
        ``channels`` not distinct channel indices.
    EstimatorDesignError
        The augmented pair is not detectable: ``(C, A)`` is not, or the rank
        condition (K10) fails (more disturbance states than outputs, a
        transmission zero at ``z = 1``, a disturbance the outputs cannot tell
        from a constant state). The message says which and what to try.

    Examples
    --------
    The servo with an unknown constant load torque at its input:

    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> aug = pc.estimator.with_disturbance_states(servo, where="input")
    >>> aug.n, aug.state_labels[-1]
    (5, 'd_u')
    >>> est = pc.design_kalman(aug, W=[1e-6] * 4 + [1e-4], V=1e-6)
    >>> est.L.shape
    (5, 1)
    """
    sysm = as_system(system)
    where = check_option("where", where, DisturbanceEntry)  # type: ignore[assignment]
    n, m, p = sysm.n, sysm.m, sysm.p
    if where == "input":
        chosen = _channels(channels, m, "input")
        Bd, Cd = sysm.B[:, chosen], sysm.D[:, chosen]
        labels = [sysm.input_labels[j] for j in chosen]
    else:
        chosen = _channels(channels, p, "output")
        Bd, Cd = np.zeros((n, len(chosen))), np.eye(p)[:, chosen]
        labels = [sysm.output_labels[j] for j in chosen]
    nd = len(chosen)
    if nd > p:
        raise EstimatorDesignError(
            f"{nd} disturbance states but only p = {p} measured outputs: at most p constant disturbances can "
            f"be told apart (rank (K10) <= n + p); give channels= with at most {p} {where}s")
    require_detectable(sysm.A, sysm.C, what="(C, A) of the plant")
    rank, margin = _rank_at_one(sysm.A, Bd, sysm.C, Cd)
    if rank < n + nd:
        why = ("the plant has a transmission zero at z = 1 from these inputs, so a constant input "
               "disturbance leaves the outputs unchanged" if where == "input" else
               "a constant state (an integrator) already moves these outputs as the offset would")
        raise EstimatorDesignError(
            f"the {where} disturbance model is not detectable: rank [A - I, B_d; C, C_d] = {rank} < "
            f"n + n_d = {n + nd} (Pannocchia & Rawlings 2003; smallest relative singular value "
            f"{margin:.2g}): "
            f"{why}; choose other or fewer channels, or the other side (where='output' or 'input')")
    Aa = np.block([[sysm.A, Bd], [np.zeros((nd, n)), np.eye(nd)]])
    Ba = np.vstack([sysm.B, np.zeros((nd, m))])
    Ca = np.hstack([sysm.C, Cd])
    Ea = np.vstack([sysm.E, np.zeros((nd, sysm.l))]) if sysm.l else None
    names = sysm.names()
    units = dict(sysm.units)
    if sysm.state_names is not None:  # d_<channel>, in the unit of its channel
        new = [f"d_{s}" for s in labels]
        names["states"] = (*sysm.state_names, *new)
        units.update({d: units[s] for d, s in zip(new, labels, strict=True) if s in units})
    names["units"] = units or None
    return DiscreteSystem(Aa, Ba, Ca, sysm.D, Ea, dt=sysm.dt, **names)
