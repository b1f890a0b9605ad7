"""Muscle power with the generation-positive sign, and its positive and negative work.

Power is positive when the muscle generates (shortens under tension): :math:`P = -F v`, with velocities
positive in lengthening (the sign convention of :mod:`cyclecli.model.musculotendon.curves`). The muscle work of
simulated records (:mod:`cyclecli.model.work`) is built on these.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fiber_power_W", "musculotendon_power_W", "positive_negative_work_J"]


def fiber_power_W(fiber_force_N, fiber_velocity_m_s, /):
    """Power delivered by the fibres, ``-F_M v_M`` (W): positive when shortening under tension (generation)."""
    return -np.asarray(fiber_force_N, dtype=float) * np.asarray(fiber_velocity_m_s, dtype=float)


def musculotendon_power_W(tendon_force_N, mt_velocity_m_s, /):
    """Power delivered by the whole musculotendon to the skeleton, ``-F_T v_MT`` (W), generation positive."""
    return -np.asarray(tendon_force_N, dtype=float) * np.asarray(mt_velocity_m_s, dtype=float)


def positive_negative_work_J(power_W, time_s, /):
    """Positive and negative work of sampled powers (generation > 0), integrating each sign separately.

    Parameters
    ----------
    power_W : array_like, shape (n,) or (n, m)
        Power samples (time on axis 0), e.g. :func:`fiber_power_W` of m muscles.
    time_s : array_like, shape (n,)
        Increasing sample times.

    Returns
    -------
    positive_J, negative_J : ndarray, shape () or (m,)
        Integrals of ``max(P, 0)`` and ``min(P, 0)`` of the piecewise-linear interpolant of P; an interval
        whose ends differ in sign is split at its zero crossing, so ``positive + negative`` equals the
        trapezoidal integral of P exactly.
    """
    p = np.asarray(power_W, dtype=float)
    t = np.asarray(time_s, dtype=float)
    if p.shape[0] != t.shape[0] or t.ndim != 1:
        raise ValueError("power_W must have the samples of time_s on axis 0")
    if np.any(np.diff(t) <= 0):
        raise ValueError("time_s must be strictly increasing")
    dt = np.diff(t).reshape((-1,) + (1,) * (p.ndim - 1))
    p0, p1 = p[:-1], p[1:]
    pos0, pos1 = np.maximum(p0, 0.0), np.maximum(p1, 0.0)
    neg0, neg1 = np.minimum(p0, 0.0), np.minimum(p1, 0.0)
    cross = (p0 * p1) < 0.0
    # at a crossing the positive end contributes a triangle 0.5 * P_pos * dt * P_pos / (P_pos - P_neg)
    denom = np.where(cross, np.abs(p0) + np.abs(p1), 1.0)
    pos = np.where(cross, 0.5 * dt * (pos0 + pos1) ** 2 / denom, 0.5 * dt * (pos0 + pos1))
    neg = np.where(cross, -0.5 * dt * (neg0 + neg1) ** 2 / denom, 0.5 * dt * (neg0 + neg1))
    return pos.sum(axis=0), neg.sum(axis=0)
