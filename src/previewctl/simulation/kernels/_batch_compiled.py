r"""The compiled twin of the batch loop's unsaturated step (:func:`.batch._folded`).

One step of every member is the product of :func:`.batch._folded`,

.. math::

    \begin{bmatrix} z(k+1) \\ u(k) \\ C x(k) \end{bmatrix} =
    G \begin{bmatrix} v(k) \\ z(k) \end{bmatrix} + \begin{bmatrix} c(k) \\ 0 \\ 0 \end{bmatrix},

with a ``G`` per member, evaluated entry by entry over the contiguous member axis: an entry that
is zero in every member is skipped, one that every member shares (the design's gains, ``C``, the
error sum's identity) is one number times a row, only the others are read per member (the
plant's rows). The state of all members stays in one ``(m + nz, size)`` work array between the
steps and each step writes ``x(k), u(k), C x(k)`` straight into its row of the result, whose
squares it sums per member on the way (the energy screen of :attr:`.batch.Rows.energy`). The
products are those of the numpy step, in the same order (``sum_j`` from ``j = 0``, then
``c(k)``), so the two routes agree to round-off (``tests/test_batch.py`` holds them to 1e-12).

Imported only when the compiled route runs (importing it imports numba); without numba,
:func:`previewctl._numba.jit` returns the Python function (correct and slow: the numpy route is
the one to run then).
"""

from __future__ import annotations

import numpy as np

from ..._numba import jit

__all__ = ["folded"]

#: the kinds of an entry of ``G`` (``kinds[i, j]``)
ZERO, SHARED, OWN = 0, 1, 2


@jit
def folded(
    G: np.ndarray, kinds: np.ndarray, V: np.ndarray, Cc: np.ndarray, lo: int, z0: np.ndarray, n: int,
    out: np.ndarray, energy: np.ndarray,
) -> None:  # pragma: no cover - compiled by numba; the numpy route is tested against it
    """The unsaturated loop of every member (module docstring).

    Parameters
    ----------
    G : (nz + m + p, m + nz, size)
        The step's matrix per member, time-major (``G[i, j, b]``).
    kinds : (nz + m + p, m + nz) int64
        ``ZERO`` (skipped), ``SHARED`` (``G[i, j, 0]`` for every member) or ``OWN``.
    V : (N, m, 1 or size)
        ``v(k)``, shared by the members or one per member.
    Cc : (N, hi - lo, 1 or size)
        ``c(k)`` on its channels ``lo .. hi - 1`` of ``z`` (the others are zero).
    lo : int
    z0 : (nz, 1 or size)
    n : int
        The plant's order (``x`` is the first ``n`` entries of ``z``).
    out : (N, n + m + p, size), written
        ``x(k), u(k), C x(k)`` of every sample.
    energy : (size,), written
        Per member, the sum over the run of ``|z(k)|^2 + |u(k)|^2 + |C x(k)|^2``.
    """
    rows, cols, size = G.shape
    N, m = V.shape[0], V.shape[1]
    nz = cols - m
    shared_v, shared_c, shared_z0 = V.shape[2] == 1, Cc.shape[2] == 1, z0.shape[1] == 1
    w = np.empty((cols, size))  # [v(k); z(k)]
    acc = np.empty((rows, size))  # [z(k+1); u(k); C x(k)]
    for i in range(nz):
        for b in range(size):
            w[m + i, b] = z0[i, 0] if shared_z0 else z0[i, b]
    for b in range(size):
        energy[b] = 0.0
    for k in range(N):
        for j in range(m):
            if shared_v:
                s = V[k, j, 0]
                for b in range(size):
                    w[j, b] = s
            else:
                for b in range(size):
                    w[j, b] = V[k, j, b]
        # [z(k+1); u(k); C x(k)] = G [v(k); z(k)] + [c(k); 0; 0]
        for i in range(rows):
            for b in range(size):
                acc[i, b] = 0.0
            for j in range(cols):
                kind = kinds[i, j]
                if kind == OWN:
                    for b in range(size):
                        acc[i, b] += G[i, j, b] * w[j, b]
                elif kind == SHARED:
                    g = G[i, j, 0]
                    for b in range(size):
                        acc[i, b] += g * w[j, b]
        for i in range(Cc.shape[1]):
            if shared_c:
                c = Cc[k, i, 0]
                for b in range(size):
                    acc[lo + i, b] += c
            else:
                for b in range(size):
                    acc[lo + i, b] += Cc[k, i, b]
        for i in range(n):
            for b in range(size):
                out[k, i, b] = w[m + i, b]
        for i in range(nz, rows):
            for b in range(size):
                out[k, n + i - nz, b] = acc[i, b]
        for i in range(nz):
            for b in range(size):
                energy[b] += w[m + i, b] * w[m + i, b]
                w[m + i, b] = acc[i, b]
        for i in range(nz, rows):
            for b in range(size):
                energy[b] += acc[i, b] * acc[i, b]
