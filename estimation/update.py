"""One gated EKF measurement update, with filterpy or as a Schmidt (consider) update.

Every sensor of :class:`merrow.estimation.ekf.NavigationEkf` goes through
:func:`gated_update`: the innovation is gated with its Mahalanobis distance, and then
fused either by filterpy's ``ExtendedKalmanFilter.update`` (``residual=`` wraps angles)
or, when only some states may change, by a Schmidt-Kalman update in Joseph form.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from merrow.estimation.sensors import Measurement
from merrow.frames import FloatArray, wrap_angle

Outcome = Literal["accepted", "inflated", "gated", "singular"]
"""What became of a measurement: fused, fused with its noise inflated onto the gate,
rejected by the gate, or rejected for a singular innovation covariance."""


def gated_update(
    kf: ExtendedKalmanFilter,
    m: Measurement,
    gate: float,
    inflate: bool = False,
    corrects: np.ndarray | None = None,
) -> Outcome:
    """Gate ``m`` against ``gate`` (squared Mahalanobis distance), then fuse it into ``kf``.

    Args:
        kf: The filter; its ``x`` and ``P`` are updated in place on success.
        m: The linearised measurement.
        gate: Largest squared Mahalanobis distance fused as it is.
        inflate: Fuse a measurement beyond the gate with its noise scaled up to put it on
            the gate instead of rejecting it (for a pseudo-measurement whose error is not
            white and which must not lock itself out).
        corrects: Mask over the state of what the update may change; None: everything.
    """
    angles = m.angles
    any_angle = bool(angles.any())

    def residual(a: FloatArray, b: FloatArray) -> FloatArray:
        y = np.subtract(a, b)
        if any_angle:
            y[angles] = wrap_angle(y[angles])
        return y

    h = m.jacobian
    p = kf.P
    s = h @ p @ h.T + m.noise
    y = residual(m.z, m.predicted)
    try:
        chol = np.linalg.cholesky(s)
    except np.linalg.LinAlgError:
        return "singular"
    w = np.linalg.solve(chol, y)
    d2 = float(w @ w)
    noise = m.noise
    outcome: Outcome = "accepted"
    if not math.isfinite(d2) or d2 > gate:
        if not (inflate and math.isfinite(d2)):
            return "gated"
        outcome = "inflated"
        # scale the whole innovation covariance: H P H^T + c R = (d2 / gate) S
        extra = d2 / gate
        noise = noise * extra + (extra - 1.0) * (s - m.noise)
    if corrects is None:
        kf.update(m.z, HJacobian=lambda _x: h, Hx=lambda _x: m.predicted, R=noise, residual=residual)
    else:
        # Schmidt (consider) update: states outside ``corrects`` keep their value;
        # the Joseph form keeps the covariance right for this suboptimal gain
        pht = p @ h.T
        gain = np.linalg.solve(h @ pht + noise, pht.T).T
        gain[~corrects] = 0.0
        kf.x = kf.x + gain @ y
        i_kh = np.eye(len(kf.x)) - gain @ h
        kf.P = i_kh @ p @ i_kh.T + gain @ noise @ gain.T
    p = kf.P
    p += p.T
    p *= 0.5
    return outcome
