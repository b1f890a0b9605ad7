r"""First-order activation dynamics, exactly Neptune & Hull (1998) eq. 2.

.. math::

    \frac{da}{dt} = \begin{cases} (u - a)\,(c_1 u + c_2) & u \ge a \\ (u - a)\,c_2 & u < a \end{cases},
    \qquad c_1 = \tau_{act}^{-1} - \tau_{deact}^{-1}, \quad c_2 = \tau_{deact}^{-1},

with excitation :math:`u \in [0, 1]`, activation :math:`a` and NH98's time constants
:math:`\tau_{act} = 50` ms, :math:`\tau_{deact} = 65` ms (Winters & Stark 1988). The rising rate depends on the
excitation: the time constant of a rise towards ``u`` is :math:`1/(c_1 u + c_2)`, i.e. :math:`\tau_{act}` only
for ``u = 1`` (56.5 ms for ``u = 0.5``, :math:`\tau_{deact}` for ``u -> 0``); a fall always has
:math:`\tau_{deact}`.

For a constant excitation the equation is linear in ``a`` with the constant rate :math:`k = c_1 u + c_2`
(rising) or :math:`k = c_2` (falling); ``a`` moves monotonically towards ``u`` and never crosses it, so the
branch does not switch and :math:`a(t) = u + (a_0 - u)\,e^{-k t}` exactly. :func:`activation_step_exact` uses
this to advance activation exactly over a step with constant excitation; :func:`activation_rate` is the
right-hand side for general integrators and :func:`activation_decay_rate` the rate ``k`` (minus the diagonal
Jacobian entry) for exponential and linearly implicit integrators.

References
----------
Neptune RR, Hull ML (1998) Evaluation of performance criteria for simulation of submaximal steady-state
cycling using a forward dynamic model. J Biomech Eng 120:334-341 (eq. 2 and its time constants).

Raasch CC, Zajac FE, Ma B, Levine WS (1997) Muscle coordination of maximum-speed pedaling. J Biomech
30:595-602 (the same first-order model).

Winters JM, Stark L (1988) Estimated mechanical properties of synergistic muscles involved in movements of a
variety of human joints. J Biomech 21:1027-1041 (the time constants).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "TAU_ACT_S",
    "TAU_DEACT_S",
    "activation_constants",
    "activation_decay_rate",
    "activation_rate",
    "activation_rate_scalar",
    "activation_step_exact",
    "activation_step_response",
]

TAU_ACT_S = 0.050
"""Activation time constant of NH98 eq. 2 (s)."""
TAU_DEACT_S = 0.065
"""Deactivation time constant of NH98 eq. 2 (s)."""


def activation_constants(*, tau_act_s=TAU_ACT_S, tau_deact_s=TAU_DEACT_S) -> tuple[float, float]:
    """``(c1, c2)`` of NH98 eq. 2 (1/s): ``c1 = 1/tau_act - 1/tau_deact``, ``c2 = 1/tau_deact``."""
    return 1.0 / tau_act_s - 1.0 / tau_deact_s, 1.0 / tau_deact_s


@njit(cache=True, error_model="numpy", inline="always")
def activation_decay_rate(u, a, tau_act_s, tau_deact_s):
    """Rate ``k`` (1/s) of NH98 eq. 2 at constant ``u``: ``da/dt = k (u - a)``.

    ``k = c1 u + c2`` when ``u >= a`` (rise), ``c2`` otherwise; ``-k`` is the diagonal Jacobian entry
    ``d(da/dt)/da``.
    """
    c2 = 1.0 / tau_deact_s
    if u >= a:
        return (1.0 / tau_act_s - c2) * u + c2
    return c2


@njit(cache=True, error_model="numpy")
def activation_rate_scalar(u, a, tau_act_s, tau_deact_s):
    """da/dt for one muscle (1/s), NH98 eq. 2: ``(u - a)(c1 u + c2)`` if ``u >= a`` else ``(u - a) c2``."""
    return (u - a) * activation_decay_rate(u, a, tau_act_s, tau_deact_s)


@njit(cache=True, error_model="numpy")
def activation_rate(excitation, activation, tau_act_s, tau_deact_s, out):
    """Activation rates of n muscles (NH98 eq. 2), allocation-free numba kernel.

    Parameters
    ----------
    excitation : ndarray, shape (n,)
        Neural excitations u in [0, 1].
    activation : ndarray, shape (n,)
        Activations a.
    tau_act_s, tau_deact_s : float
        Time constants (s); NH98: :data:`TAU_ACT_S` = 0.050 and :data:`TAU_DEACT_S` = 0.065.
    out : ndarray, shape (n,)
        Filled with da/dt (1/s).
    """
    for i in range(excitation.shape[0]):
        u = excitation[i]
        a = activation[i]
        out[i] = (u - a) * activation_decay_rate(u, a, tau_act_s, tau_deact_s)


@njit(cache=True, error_model="numpy")
def activation_step_exact(excitation, activation, dt_s, tau_act_s, tau_deact_s, out):
    r"""Advance activations exactly over ``dt_s`` with the excitation held constant (numba kernel).

    Parameters
    ----------
    excitation : ndarray, shape (n,)
        Excitations u, constant over the step.
    activation : ndarray, shape (n,)
        Activations at the start of the step.
    dt_s : float
        Step (s), >= 0.
    tau_act_s, tau_deact_s : float
        Time constants (s).
    out : ndarray, shape (n,)
        Filled with the activations at the end of the step (may be the ``activation`` array itself).

    Notes
    -----
    :math:`a(t + \Delta t) = u + (a - u)\,e^{-k\Delta t}` with :math:`k = c_1 u + c_2` (rise) or :math:`c_2`
    (fall): exact, because NH98 eq. 2 is linear in ``a`` at constant ``u`` and ``a`` cannot cross ``u``.
    """
    for i in range(excitation.shape[0]):
        u = excitation[i]
        a = activation[i]
        k = activation_decay_rate(u, a, tau_act_s, tau_deact_s)
        out[i] = u + (a - u) * math.exp(-dt_s * k)


def activation_step_response(t_s, /, *, initial_activation, excitation, tau_act_s=TAU_ACT_S,
                             tau_deact_s=TAU_DEACT_S):
    r"""Analytic activation after a step of excitation at t = 0 (NH98 eq. 2 with constant u).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Times after the step (s), >= 0.
    initial_activation : float
        a(0).
    excitation : float
        Constant excitation u after the step.
    tau_act_s, tau_deact_s : float
        Time constants (s); defaults: NH98's 0.050 and 0.065.

    Returns
    -------
    ndarray, shape (n,)
        :math:`a(t) = u + (a_0 - u) e^{-k t}` with :math:`k = c_1 u + c_2` if :math:`u \ge a_0` (rise) and
        :math:`k = c_2` otherwise (fall).
    """
    t = np.asarray(t_s, dtype=float)
    if np.any(t < 0):
        raise ValueError("t_s must be >= 0")
    c1, c2 = activation_constants(tau_act_s=tau_act_s, tau_deact_s=tau_deact_s)
    k = c1 * excitation + c2 if excitation >= initial_activation else c2
    return excitation + (initial_activation - excitation) * np.exp(-t * k)
