"""The adaptive laws' closed-loop kernels, beside the laws they run.

- :mod:`.loop`: :func:`~.loop.simulate_adaptive_linear` and :func:`~.loop.adaptive_trace`, the
  closed loop of a linear plant under an MRAC or APC design in one call, the kernel the ``"apc"``
  and ``"mrac"`` kinds hand out to :func:`previewctl.simulate` (``Kind.kernel``);
- :mod:`._compiled` (numba) and :mod:`._numpy`: the two bodies of that loop;
- :mod:`.tiering`: which of them a run takes.

Nothing here is imported by ``import previewctl`` (the compiled body imports numba).
"""

#: runs shorter than this always use the plain adaptive loop; longer ones may use the compiled one
#: (:mod:`.tiering`)
FAST_ADAPTIVE_MIN_STEPS = 5000

__all__ = ["FAST_ADAPTIVE_MIN_STEPS"]
