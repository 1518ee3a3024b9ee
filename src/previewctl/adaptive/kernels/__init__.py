"""The adaptive laws' closed-loop kernels, beside the laws they run.

- :mod:`.loop`: :func:`~.loop.simulate_adaptive_linear` and :func:`~.loop.adaptive_trace`, the
  closed loop of a linear plant under an MRAC or APC design in one call, the kernel the ``"apc"``
  and ``"mrac"`` kinds hand out to :func:`previewctl.simulate` (``Kind.kernel``);
- :mod:`._compiled` (numba) and :mod:`._numpy`: the two bodies of that loop;
- :mod:`.tiering`: which route a run takes (a function of the call and of numba's cache files).

Nothing here is imported by ``import previewctl`` (the compiled body imports numba).
"""

__all__: list[str] = []
