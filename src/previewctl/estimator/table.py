"""The ``[estimator]`` table: read the state through a steady-state Kalman filter (output feedback).

.. code-block:: toml

    [estimator]
    V = 1e-4                # measurement noise covariance: a number, the diagonal or the p x p matrix
    W = 1e-5                # process noise covariance: on the state (n x n), or on G's columns
    G = "B"                 # optional: "B" (the noise enters with the inputs) or an n x q matrix
    S = [[0.0]]             # optional cross-covariance (n x p, or q x p with G)
    form = "current"        # x(k|k); or "predictor", x(k|k-1)
    disturbance = "input"   # optional: constant disturbance states ("input" or "output"), offset-free
    channels = [0]          # which inputs or outputs (default: all)
    disturbance_W = 1e-2    # their random-walk variance (number or one per state)
    x0_hat = [0, 0, 0, 0]   # optional prior estimate before y(0) (the estimator's whole state)
    integrate = "auto"      # the error sum adds up y ("measurement"), C x_hat ("estimate") or C x_hat plus
                            # the low-passed residual ("filtered"); "auto": the estimate with one
                            # disturbance state per output, else filtered

The filter is :func:`~previewctl.design_kalman` on the design model (with
:func:`~previewctl.estimator.with_disturbance_states` when ``disturbance`` is
given); the controller the ``[design]`` table describes then reads only the
measured outputs (:func:`~previewctl.estimator.with_estimator`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from .._checks import array, choice, expected, integer, table
from .._validation import FloatArray
from ..errors import ConfigError
from ..kinds.schema import REQUIRED, Option
from ..options import DisturbanceEntry, EstimatorForm, IntegrateSource
from ..system import DiscreteSystem
from .disturbance import with_disturbance_states
from .kalman import design_kalman

__all__ = ["ESTIMATOR_KEYS", "ESTIMATOR_OPTIONS", "EstimatorSpec", "parse_estimator"]

#: the keys of the table, written once: name, meaning, default, type (for a form that edits them:
#: ``previewctl tune``'s estimator panel is drawn from these); :func:`parse_estimator` checks the values
#: and their sizes against the model, and reads its defaults from here
ESTIMATOR_OPTIONS: tuple[Option, ...] = (
    Option.array("V", "measurement-noise covariance: a number, the diagonal or the p x p matrix", REQUIRED),
    Option.array("W", "process-noise covariance: on the state (n x n), or on the columns of G", REQUIRED),
    Option.array("G", 'how the process noise enters: "B" (with the inputs) or an n x q matrix; the identity '
                 "when left out", None, words=("B",)),
    Option.array("S", "cross-covariance E[w v'] (n x p, or q x p with G); zero when left out", None),
    Option.choice("form", 'the estimate the law reads: x(k|k) ("current") or x(k|k-1) ("predictor")',
                  "current", EstimatorForm),
    Option.choice("disturbance", 'constant disturbance states for offset-free estimation: "input" or '
                  '"output"', None, DisturbanceEntry),
    Option.integers("channels", "the inputs or outputs the disturbance states act on (default: all)", None),
    Option.array("disturbance_W", "the disturbance states' random-walk variance (a number or one per state)",
                 1e-2),
    Option.array("x0_hat", "the prior estimate before y(0), of the estimator's whole state (default zero)",
                 None),
    Option.choice("integrate", 'the error sum adds up y ("measurement"), C x_hat ("estimate") or C x_hat '
                  'plus the low-passed residual ("filtered"); "auto": the estimate with one disturbance '
                  "state per output, else filtered", "auto", IntegrateSource),
)
ESTIMATOR_KEYS: tuple[str, ...] = tuple(o.name for o in ESTIMATOR_OPTIONS)
_DEFAULT = {o.name: o.default for o in ESTIMATOR_OPTIONS}


@dataclass(frozen=True, eq=False)
class EstimatorSpec:
    """The checked ``[estimator]`` table: the arguments of ``design_kalman`` and ``with_estimator``."""

    W: FloatArray
    V: FloatArray
    S: FloatArray | None
    G: FloatArray | None
    form: str
    disturbance: str | None
    channels: tuple[int, ...] | None
    x0_hat: FloatArray | None
    integrate: str = "auto"

    def wrap_options(self) -> dict[str, Any]:
        """The keywords of :func:`~previewctl.estimator.with_estimator` besides the filter."""
        return {"disturbance": self.disturbance, "channels": self.channels, "x0_hat": self.x0_hat,
                "integrate": self.integrate}

    def own_options(self, sysm: DiscreteSystem, kind: str, *, key: str = "estimator") -> dict[str, Any]:
        """The keywords of a design that takes the filter itself (``Kind.takes_estimator``: the
        self-tuning controller from outputs): the filter on the design model and ``x0_hat``.

        Such a design identifies the plant from ``u`` and ``y``: disturbance states are refused.
        """
        if self.disturbance is not None:
            raise ConfigError(f"{key}.disturbance: a {kind} design identifies the plant from u and y; "
                              "disturbance states are for a fixed design read through a filter")
        return {"estimator": self.design(sysm), "x0_hat": self.x0_hat}

    def model(self, sysm: DiscreteSystem) -> DiscreteSystem:
        """The estimator's model: the design model, with the disturbance states when asked for."""
        if self.disturbance is None:
            return sysm
        return with_disturbance_states(sysm, where=self.disturbance,  # type: ignore[arg-type]
                                       channels=self.channels)

    def design(self, sysm: DiscreteSystem) -> Any:
        """The Kalman filter on :meth:`model`."""
        return design_kalman(self.model(sysm), W=self.W, V=self.V, S=self.S, G=self.G,
                             form=self.form)  # type: ignore[arg-type]


def _covariance(key: str, value: Any, size: int) -> FloatArray:
    """A covariance given as a number (times I), a diagonal or a matrix."""
    arr = array(key, value)
    if arr.ndim == 0:
        return float(arr) * np.eye(size)
    if arr.ndim == 1:
        if arr.shape != (size,):
            raise expected(key, f"a number, a list of {size} numbers (the diagonal) or a {size} x {size} "
                           "matrix", arr.tolist())
        return np.diag(arr)
    if arr.shape != (size, size):
        raise expected(key, f"a {size} x {size} matrix", arr.tolist())
    return arr


def parse_estimator(raw: Any, sysm: DiscreteSystem, *, key: str = "estimator") -> EstimatorSpec:
    """Check an ``[estimator]`` table against the design model ``sysm`` (sizes; the filter the rest).

    ``key`` is what the messages name (``estimator``, or ``design[0].estimator`` in a campaign).

    Parameters
    ----------
    raw : dict
        The table.
    sysm : DiscreteSystem
        The design model.
    key : str

    Returns
    -------
    EstimatorSpec

    Raises
    ------
    ConfigError
        An unknown key, a value of the wrong type or size.

    Examples
    --------
    >>> import previewctl as pc
    >>> from previewctl.estimator.table import parse_estimator
    >>> spec = parse_estimator({"V": 1e-4, "W": 1e-5, "G": "B"}, pc.models.servomechanism())
    >>> spec.design(pc.models.servomechanism()).form
    'current'
    """
    e = table(key, raw, ESTIMATOR_KEYS)
    if "V" not in e:
        raise ConfigError(f"{key}.V: required (the measurement noise covariance, p x p)")
    if "W" not in e:
        raise ConfigError(f"{key}.W: required (the process noise covariance: on the state, or on G's "
                          "columns)")
    disturbance = choice(f"{key}.disturbance", e["disturbance"], DisturbanceEntry) if "disturbance" in e \
        else None
    for name in ("channels", "disturbance_W"):
        if name in e and disturbance is None:
            raise ConfigError(f'{key}.{name}: only with disturbance = "input" or "output"')
    channels = None
    if "channels" in e:
        if not isinstance(e["channels"], list) or not e["channels"]:
            raise expected(f"{key}.channels", "a non-empty list of channel indices", e["channels"])
        channels = tuple(integer(f"{key}.channels[{i}]", c) for i, c in enumerate(e["channels"]))
    size = sysm.m if disturbance == "input" else sysm.p
    nd = 0 if disturbance is None else len(channels) if channels is not None else size
    G: FloatArray | None = None
    q = sysm.n
    if "G" in e:
        if e["G"] == "B":
            G = sysm.B
        else:
            G = array(f"{key}.G", e["G"])
            G = G.reshape(-1, 1) if G.ndim == 1 else G
            if G.ndim != 2 or G.shape[0] != sysm.n:
                raise expected(f"{key}.G", f'"B" or a matrix of n = {sysm.n} rows', e["G"])
        q = G.shape[1]
    W = _covariance(f"{key}.W", e["W"], q)
    V = _covariance(f"{key}.V", e["V"], sysm.p)
    S = None
    if "S" in e:
        S = array(f"{key}.S", e["S"])
        S = S.reshape(-1, 1) if S.ndim == 1 else S
        if S.shape != (q, sysm.p):
            raise expected(f"{key}.S", f"a {q} x {sysm.p} matrix (the cross-covariance)", e["S"])
    if nd:
        # the disturbance states: their own random-walk variance, appended to the noise model
        dW = _covariance(f"{key}.disturbance_W", e.get("disturbance_W", _DEFAULT["disturbance_W"]), nd)
        W = sla.block_diag(W, dW)
        if G is not None:
            G = sla.block_diag(G, np.eye(nd))
        if S is not None:
            S = np.vstack([S, np.zeros((nd, sysm.p))])
    x0 = None
    if "x0_hat" in e:
        x0 = array(f"{key}.x0_hat", e["x0_hat"])
        if x0.shape != (sysm.n + nd,):
            raise expected(f"{key}.x0_hat", f"a list of {sysm.n + nd} numbers (the estimator's state)",
                           e["x0_hat"])
    form = choice(f"{key}.form", e.get("form", _DEFAULT["form"]), EstimatorForm)
    integrate = choice(f"{key}.integrate", e.get("integrate", _DEFAULT["integrate"]), IntegrateSource)
    return EstimatorSpec(W=W, V=V, S=S, G=G, form=form, disturbance=disturbance, channels=channels, x0_hat=x0,
                         integrate=integrate)
