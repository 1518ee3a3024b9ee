"""What the two direct adaptive kinds (APC and MRAC) share: their class, kernel, radius and JSON."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..adaptive import AdaptiveController
from ..kinds import REQUIRED, Option
from ..options import Law
from ..system import DiscreteSystem

__all__ = [
    "adaptive_dict", "batch_kernel", "common_options", "design_of", "kernel", "owns", "radius", "to_dict",
]


def design_of(obj: Any) -> AdaptiveController:
    """The design of an adaptive design or runtime."""
    return obj if isinstance(obj, AdaptiveController) else obj.design


def owns(name: str) -> Any:
    """``owns`` of the kind ``name``: the design's ``kind`` says which direct law it is."""
    return lambda obj: design_of(obj).kind == name


def kernel(rt: Any, plant: Any, sig: Any, choice: Any = "auto") -> Any:
    """The compiled adaptive loop on a linear plant when the call asks for it (adaptive.kernels.tiering)."""
    from ..adaptive.kernels import tiering

    data = rt.kernel_data()
    if not isinstance(data, AdaptiveController) or not isinstance(plant, DiscreteSystem):
        return None
    # the kernel module imports numba, so it is imported only when the route is taken
    if not tiering.adaptive_compiled(choice, sig.steps, data.regressor_size):
        return None
    from ..adaptive.kernels.loop import adaptive_trace
    from ..simulation.result import Trace

    return lambda bound: Trace(**adaptive_trace(plant, data, sig, bound, backend="numba"))


def batch_kernel(designs: Any, plants: Any, sig: Any, bound: float) -> Any:
    """Many members at once (``simulate_batch``): :mod:`previewctl.adaptive.kernels.batch`.

    The closed-loop radius of a member is known when its design never moves the feedback gains
    (APC with ``adapt="preview"``): then the batched eigenvalues of the plants under ``K0``'s
    feedback, NaN otherwise, as :func:`radius` says for one run.
    """
    from ..adaptive.kernels.batch import run
    from ..simulation.kernels.batch import BatchRun
    from ..simulation.kernels.linear import Mats, closed_loop_radius

    ds = [design_of(d) for d in designs]
    if not all(isinstance(d, AdaptiveController) for d in ds):
        raise TypeError("the adaptive batch kernel runs AdaptiveController designs (APC, MRAC)")
    rows, first, reasons = run(plants, ds, sig, bound)

    def loop_radius() -> Any:
        size = plants.size
        out = np.full(size, np.nan)
        fixed = {id(d): d.fixed_feedback() for d in ds}
        known = [(i, g) for i in range(size) if (g := fixed[id(ds[i if len(ds) > 1 else 0])]) is not None]
        if not known:
            return out
        sel = np.array([i for i, _ in known])
        Kx = np.stack([g[0] for _, g in known])
        kis = [g[1] for _, g in known if g[1] is not None]
        Ki = np.stack(kis) if kis else None
        mats = Mats(plants.A[sel], plants.B[sel], plants.C[sel], plants.D[sel], plants.E[sel])
        out[sel] = closed_loop_radius(mats, Kx, Ki, sel.size)
        return out

    return BatchRun(rows, first, tuple(reasons), loop_radius)


def radius(rt: Any, plant: Any) -> float | None:
    """Known when the feedback gains never adapt (APC with ``adapt="preview"``)."""
    if not isinstance(plant, DiscreteSystem):
        return None
    gains = design_of(rt).fixed_feedback()
    if gains is None:
        return None
    from ..simulation.kernels import feedback_radius

    return feedback_radius(plant, *gains)


def adaptive_dict(ctrl: AdaptiveController) -> dict[str, Any]:
    """The adaptation law of a direct adaptive design, JSON-ready."""
    G = ctrl.law.Gamma
    diagonal = not np.any(G - np.diag(np.diag(G)))
    return {
        "kind": ctrl.kind,
        "law": ctrl.law.kind,
        "error_model": ctrl.error_model,
        "Gamma_diagonal" if diagonal else "Gamma": np.diag(G).tolist() if diagonal else G.tolist(),
        "step": ctrl.law.step,
        "projection": ctrl.law.projection,
        "sigma": ctrl.law.sigma,
        "dead_zone": ctrl.law.dead_zone,
        "blocks": [[name, i, j] for name, i, j in ctrl.blocks],
        "K0": ctrl.K0.tolist(),
    }


def to_dict(ctrl: AdaptiveController) -> dict[str, Any]:
    return {"adaptive": adaptive_dict(ctrl)}


def common_options(
    projection: Option, *, step: float = 1.0, gamma_words: tuple[str, ...] = ()
) -> tuple[Option, ...]:
    """The options of the direct laws (``design_apc`` and ``design_mrac`` take them alike).

    ``step`` is the law's default step, ``gamma_words`` the words ``Gamma`` also takes (``"rule"``).
    """
    doc = "the adaptation gain (a number, the diagonal, or the matrix)"
    if gamma_words:
        words = " or ".join(map(repr, gamma_words))
        doc = f"the adaptation gain (a number, the diagonal, the matrix, or {words})"
    return (
        Option.array("Gamma", doc, REQUIRED, words=gamma_words),
        Option.choice("law", "the adaptation law: the paper's gradient law or the normalized one",
                      "normalized", Law),
        Option.array("lyapunov_Q", "Q of the Lyapunov equation of the error model (default I)", None),
        Option.array("L", "the error model's output matrix (default: the design's)", None),
        Option.number("step", "the normalized law's step, in (0, 2)", step, positive=True),
        projection,
        Option.number("sigma", "sigma-modification (leakage) of the law", 0.0, minimum=0.0),
        Option.number("dead_zone", "no adaptation while the error is below it", 0.0, minimum=0.0),
    )
