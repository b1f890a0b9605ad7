r"""Muscle work: the one definition used by ``simulate``, the optimiser (post-hoc criterion) and the report.

Neptune & Hull (1998), Discussion: the negative work of a muscle is the energy its fibres absorb. Here, for
every actuator, over one revolution (the 4th, the last simulated),

.. math:: W^+ = \int_{rev} \max(P_M, 0)\,dt,\qquad W^- = \int_{rev} \min(P_M, 0)\,dt,
          \qquad P_M = -F_M\,v_M

with :math:`F_M = F_T / \cos\alpha` the fibre force along the fibre (tendon force over the pennation cosine of the
constant-thickness model, :func:`cyclecli.model.musculotendon.curves.pennation_cosine`) and :math:`v_M` the fibre
velocity (lengthening positive), so that :math:`P_M > 0` when the fibre shortens under tension (it generates).

*Fibre*, not musculotendon, power: the tendon stores and returns elastic energy, so over a periodic cycle the
musculotendon and fibre work agree in total but not in their positive and negative parts; the paper's
"negative muscle work" is the fibre's.

Integration rule (the only one in the package): the piecewise-linear interpolant of the power samples,
each sign integrated separately, intervals that change sign split at their zero crossing
(:func:`cyclecli.model.musculotendon.power.positive_negative_work_J`). For samples on the crank-angle grid of a
revolution (0 .. 360 - 360/n deg) the cycle is closed: the last sample joins the first one of the next revolution,
``period_s`` later.

References
----------
Neptune RR, Hull ML (1998) J Biomech Eng 120:334-341 (Discussion: negative muscle work of BFsh and PSOAS; the
post-hoc criterion minimising negative muscle power).
"""

from __future__ import annotations

import numpy as np

from cyclecli.model.musculotendon.curves import HillCurves, pennation_cosine
from cyclecli.model.musculotendon.power import fiber_power_W as _fiber_power_from_fiber_force
from cyclecli.model.musculotendon.power import positive_negative_work_J

__all__ = ["fiber_power_W", "muscle_work_J", "revolution_period_s"]


def fiber_power_W(tendon_force_N, fiber_length_m, fiber_velocity_m_s, /, *, thickness_m, curves: HillCurves):
    """Fibre power ``-F_M v_M`` (W, generation positive) from the recorded tendon force and fibre state.

    Parameters
    ----------
    tendon_force_N, fiber_length_m, fiber_velocity_m_s : array_like, shape (n, m)
        Samples (axis 0) of m muscles: tendon force F_T (N), fibre length l_M (m), fibre velocity v_M (m/s,
        lengthening positive).
    thickness_m : array_like, shape (m,)
        Fibre "thickness" h = l_o sin(alpha_o) of each muscle (constant-thickness pennation model).
    curves : HillCurves
        For the pennation limit.

    Returns
    -------
    ndarray, shape (n, m)
        ``-(F_T / cos(alpha)) v_M``.
    """
    cos_a = pennation_cosine(fiber_length_m, thickness_m=thickness_m, curves=curves)
    return _fiber_power_from_fiber_force(np.asarray(tendon_force_N, dtype=float) / cos_a, fiber_velocity_m_s)


def revolution_period_s(time_s, /) -> float:
    """Duration of a revolution sampled at n equal crank-angle steps (0 .. 360 - 360/n deg) at times ``time_s``.

    The revolution ends one step after the last sample: ``T = (t_{n-1} - t_0) n / (n - 1)`` (the mean sample
    spacing extended by one step).
    """
    t = np.asarray(time_s, dtype=float)
    n = t.size
    if n < 2:
        raise ValueError("need at least two samples of the revolution")
    return float((t[-1] - t[0]) * n / (n - 1))


def muscle_work_J(power_W, time_s, /, *, period_s: float | None = None):
    """Positive and negative work of muscle power samples (the package's one muscle-work rule).

    Parameters
    ----------
    power_W : array_like, shape (n,) or (n, m)
        Fibre power samples (:func:`fiber_power_W`), time on axis 0.
    time_s : array_like, shape (n,)
        Strictly increasing sample times.
    period_s : float, optional
        If given, the samples cover one periodic cycle ``[t_0, t_0 + period_s)`` (a revolution on the crank-angle
        grid) and the cycle is closed by the first sample repeated at ``t_0 + period_s``. If None, the work is
        over ``[t_0, t_{n-1}]``.

    Returns
    -------
    positive_J, negative_J : ndarray, shape () or (m,)
        ``positive_J >= 0``, ``negative_J <= 0``; their sum is the trapezoidal integral of the power.
    """
    p = np.asarray(power_W, dtype=float)
    t = np.asarray(time_s, dtype=float)
    if period_s is not None:
        if not period_s > t[-1] - t[0]:
            raise ValueError("period_s must exceed the time span of the samples")
        p = np.concatenate([p, p[:1]], axis=0)
        t = np.append(t, t[0] + float(period_s))
    return positive_negative_work_J(p, t)
