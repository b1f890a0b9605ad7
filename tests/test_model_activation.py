"""NH98 eq. 2 activation dynamics against its closed form at constant excitation and an independent integrator.

The rates are written here from the paper (Neptune & Hull 1998, eq. 2, tau_act 50 ms, tau_deact 65 ms), not
taken from the module: c1 = 1/tau_act - 1/tau_deact, c2 = 1/tau_deact; rise rate c1 u + c2, fall rate c2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cyclecli.model import activation as A

C1 = 1.0 / 0.050 - 1.0 / 0.065
C2 = 1.0 / 0.065


def _eq2(u, a):
    return (u - a) * (C1 * u + C2) if u >= a else (u - a) * C2


def _integrate(u_of_t, a0, t_end, t_eval):
    def rhs(t, a):
        out = np.empty(1)
        A.activation_rate(np.array([u_of_t(t)]), a, A.TAU_ACT_S, A.TAU_DEACT_S, out)
        return out
    sol = solve_ivp(rhs, (0.0, t_end), [a0], method="DOP853", rtol=1e-12, atol=1e-14, t_eval=t_eval,
                    max_step=1e-3)
    return sol.y[0]


def test_constants_are_the_papers():
    assert A.TAU_ACT_S == 0.050 and A.TAU_DEACT_S == 0.065
    c1, c2 = A.activation_constants()
    assert c1 == pytest.approx(C1, rel=1e-15) and c2 == pytest.approx(C2, rel=1e-15)


@pytest.mark.parametrize("u,tau_ms", [(1.0, 50.0), (0.5, 56.52), (0.25, 60.47), (0.0, 65.0)])
def test_rise_time_constant_depends_on_excitation(u, tau_ms):
    """Rise towards u from a < u: time constant 1/(c1 u + c2): 50 ms at u = 1, 56.5 ms at u = 0.5."""
    tau = 1.0 / (C1 * u + C2)
    assert 1e3 * tau == pytest.approx(tau_ms, abs=0.01)
    if u > 0.0:
        a_tau = A.activation_step_response([tau], initial_activation=0.0, excitation=u)[0]
        assert a_tau == pytest.approx(u * (1.0 - math.exp(-1.0)), rel=1e-14)
        assert A.activation_decay_rate(u, 0.0, 0.05, 0.065) == pytest.approx(1.0 / tau, rel=1e-14)


@pytest.mark.parametrize("a0,u", [(1.0, 0.0), (0.8, 0.3), (0.5, 0.1)])
def test_fall_time_constant_is_tau_deact(a0, u):
    a = A.activation_step_response([0.065], initial_activation=a0, excitation=u)[0]
    assert a == pytest.approx(u + (a0 - u) * math.exp(-1.0), rel=1e-14)


@pytest.mark.parametrize("a0,u", [(0.0, 1.0), (0.2, 0.7), (0.0, 0.5), (0.1, 0.15), (1.0, 0.0), (0.8, 0.3),
                                  (0.6, 0.6)])
def test_step_response_matches_tight_ode_solve(a0, u):
    t = np.linspace(0.0, 0.4, 81)
    num = _integrate(lambda _t: u, a0, 0.4, t)
    ana = A.activation_step_response(t, initial_activation=a0, excitation=u)
    np.testing.assert_allclose(num, ana, atol=1e-10)


def test_exact_step_agrees_with_integrator_for_block_excitation():
    """A 0.12 s block of u = 0.6 starting at 0.03 s: exact piecewise update vs. a tight ODE solve."""
    def u_of_t(t):
        return 0.6 if 0.03 <= t < 0.15 else 0.0
    edges = [0.0, 0.03, 0.15, 0.4]
    a = np.array([0.1])
    a_exact = [a[0]]
    for t0, t1 in zip(edges[:-1], edges[1:], strict=True):
        u = np.array([u_of_t(0.5 * (t0 + t1))])
        A.activation_step_exact(u, a, t1 - t0, A.TAU_ACT_S, A.TAU_DEACT_S, a)
        a_exact.append(a[0])
    num = []
    for i, t_end in enumerate(edges[1:]):
        # integrate each piece separately so the solver does not step over the discontinuity
        a0 = a_exact[i]
        u = u_of_t(0.5 * (edges[i] + t_end))
        num.append(_integrate(lambda _t, u=u: u, a0, t_end - edges[i], [t_end - edges[i]])[0])
    np.testing.assert_allclose(num, a_exact[1:], atol=1e-10)


def test_rate_kernels_are_eq2():
    rng = np.random.default_rng(3)
    u = rng.uniform(0.0, 1.0, 200)
    a = rng.uniform(0.0, 1.0, 200)
    u[:5] = a[:5]  # u == a: rate 0
    out = np.empty(200)
    A.activation_rate(u, a, 0.05, 0.065, out)
    expected = np.array([_eq2(ui, ai) for ui, ai in zip(u, a, strict=True)])
    np.testing.assert_allclose(out, expected, rtol=1e-14, atol=1e-15)
    assert A.activation_rate_scalar(1.0, 0.5, 0.05, 0.065) == pytest.approx(0.5 * 20.0, rel=1e-14)
    assert A.activation_rate_scalar(0.5, 0.0, 0.05, 0.065) == pytest.approx(0.5 * (0.5 * C1 + C2), rel=1e-14)
    assert A.activation_rate_scalar(0.0, 0.5, 0.05, 0.065) == pytest.approx(-0.5 * C2, rel=1e-14)


def test_exact_step_many_small_steps_equals_one_big_step():
    u = np.array([0.9, 0.1])
    a1 = np.array([0.3, 0.7])
    a2 = a1.copy()
    A.activation_step_exact(u, a1, 0.2, 0.05, 0.065, a1)
    for _ in range(200):
        A.activation_step_exact(u, a2, 0.001, 0.05, 0.065, a2)
    np.testing.assert_allclose(a2, a1, rtol=1e-13)


def test_negative_time_rejected():
    with pytest.raises(ValueError):
        A.activation_step_response([-0.1], initial_activation=0.0, excitation=1.0)
