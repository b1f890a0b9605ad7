r"""Tabulated leg geometry: everything the right-hand side needs of a leg's configuration, on a 2-D grid.

With the foot fixed to the pedal, a leg's configuration depends only on its crank angle ``theta`` and pedal
angle ``phi``: the loop closure (:mod:`~cyclecli.model.kinematics`), the joint angles ``z(theta, phi)``, the
loop Jacobian ``dz/d(theta, phi)``, the leg's mass-matrix terms, its velocity (convective) and gravity terms of
the equations of motion (:mod:`~cyclecli.model.dynamics`), and the musculotendon lengths and moment arms
(:mod:`~cyclecli.model.musclegeometry`). :func:`build_leg_table` evaluates them once per model with the exact
routines on a grid, periodic in ``theta`` and over a range of ``phi``, and :func:`interpolate_leg` evaluates a
tensor-product cubic spline of each (bicubic Hermite patches whose nodal values and derivatives come from
cubic splines through the nodes: periodic in ``theta``, not-a-knot in ``phi``). The interpolant is C2 across
cells, so RK4 keeps its order. Both legs share the table (identical geometry; the left leg at
``theta + pi``). Outside the ``phi`` range the right-hand side falls back to the exact routines.

Tabulated quantities per node (:data:`FIELDS`, ``NV`` values; layout :mod:`cyclecli.model.layout` ``TV_*``), for
the right leg's ``q_leg = (theta, phi)``:

* ``z`` (3): hip flexion, knee flexion, ankle dorsiflexion (rad);
* ``jz`` (6): ``dz_i/dtheta, dz_i/dphi`` for i = hip, knee, ankle;
* ``m`` (3): the leg's mass-matrix terms ``M_tt, M_tp, M_pp`` (kg m^2);
* ``bv`` (6): velocity terms of the right-hand side, ``b_t = c_tt theta'^2 + c_tp theta' phi' + c_pp phi'^2``
  (coefficients of ``b_t``, then of ``b_p``; N m), exactly quadratic in the rates;
* ``g`` (2): gravity terms per unit gravitational acceleration (N m per m/s^2);
* ``lmt`` (15): musculotendon lengths (m); ``r`` (45): moment arms ``-dL/dz`` (m/rad), muscle-major.

The exact path stays available (:class:`Geometry` ``EXACT``): tests compare both routes, and the Radau
reference always uses it. The interpolation error against the exact path is measured by
``bench/tabulation_error.py`` and bounded in ``tests/test_model_tabulation.py``. This is a departure from
NH98 only in the numerics: NH98 do not describe how their SIMM/Dynamics Pipeline model evaluated the geometry.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numba
import numpy as np

from cyclecli.model.dynamics import legs_kinematics_q, mass_and_bias
from cyclecli.model.kinematics import initial_guess
from cyclecli.model.layout import (
    N_MUS_LEG,
    N_POINTS,
    N_Q,
    NV,
    Q_PHI_L,
    Q_PHI_R,
    Q_THETA,
    QD0,
    SC_SCALE,
    TG_DPHI,
    TG_DTHETA,
    TG_N_PHI,
    TG_N_THETA,
    TG_PHI0,
    TV_BV,
    TV_FIELDS,
    TV_G,
    TV_JZ,
    TV_LMT,
    TV_M,
    TV_R,
    TV_Z,
    VEC_BIAS,
)
from cyclecli.model.musclegeometry import mtu_length_and_moment_arms_into


class Geometry(enum.Enum):
    """How the right-hand side evaluates the leg geometry."""

    TABULATED = "tabulated"
    EXACT = "exact"


FIELDS = TV_FIELDS
"""Slices ``(start, stop)`` of the tabulated values of one node (layout :mod:`cyclecli.model.layout`, ``TV_*``)."""


@dataclasses.dataclass(frozen=True)
class TableGrid:
    """Grid of the leg table.

    Attributes
    ----------
    theta_step_deg : float
        Crank-angle spacing; 360 must be a multiple of it.
    phi_min_deg, phi_max_deg, phi_step_deg : float
        Pedal-angle range (toe-up +) and spacing. Where the trajectory leaves the range the right-hand side
        uses the exact routines, so the range changes only the speed, never the validity of a result. The
        shipped example stays within -27..+5 deg. Above about +10 deg toe-up the leg nears full reach around
        bottom dead centre (the loop cannot be closed above +22.5 deg there), its Jacobians grow fast and the
        spline error with them (velocity terms off by up to 2.4x their largest value at +19 deg on a 2.5 deg grid),
        so the default table stops at +10 deg.

    Notes
    -----
    Measured with the defaults (``bench/tabulation_error.py``, 3000 random points, pedal angle -55..+10 deg),
    largest error relative to the largest magnitude of each group: z 4.5e-6, jz 8.6e-5, m 2.7e-4, bv 1.4e-3,
    g 2.0e-5, lmt 9.6e-7, r 1.0e-5; on a 2 deg grid about half that (the error falls like the 3rd-4th power of
    the spacing).
    """

    theta_step_deg: float = 2.5
    phi_min_deg: float = -60.0
    phi_max_deg: float = 10.0
    phi_step_deg: float = 2.5

    def nodes_rad(self):
        """``(theta, phi)`` node angles (rad): theta in [0, 2 pi) and phi over the closed range."""
        n_t = int(round(360.0 / self.theta_step_deg))
        if not math.isclose(n_t * self.theta_step_deg, 360.0):
            raise ValueError("theta_step_deg must divide 360")
        n_p = int(round((self.phi_max_deg - self.phi_min_deg) / self.phi_step_deg)) + 1
        theta = np.arange(n_t) * math.radians(self.theta_step_deg)
        phi = math.radians(self.phi_min_deg) + np.arange(n_p) * math.radians(self.phi_step_deg)
        return theta, phi


DEFAULT_GRID = TableGrid()
"""The grid :func:`cyclecli.model.simulate.compile_model` uses by default."""


@dataclasses.dataclass(frozen=True, eq=False)
class LegTable:
    """Tabulated leg geometry (see the module docstring).

    Attributes
    ----------
    nodes : ndarray, shape (n_theta + 1, n_phi, 4, NV)
        Per node: values, ``d/dtheta * dtheta``, ``d/dphi * dphi``, ``d2/dtheta dphi * dtheta dphi`` (scaled to
        the unit cell); row ``n_theta`` repeats row 0 (periodic).
    grid : ndarray, shape (5,)
        ``(n_theta, dtheta_rad, phi0_rad, dphi_rad, n_phi)``.

    The exact values at the nodes are ``nodes[:-1, :, 0]``.
    """

    nodes: np.ndarray
    grid: np.ndarray


@numba.njit(cache=True, nogil=True, error_model="numpy")
def node_values(thetas, phis, geo, txt, tyt, com, mass, inertia, hcodes, coefs, scale, out):
    """Exact tabulated values at every node (NaN where the loop cannot be closed)."""
    z = np.zeros((2, 3))
    zd = np.zeros((2, 3))
    zdd_c = np.zeros((2, 3))
    jz = np.zeros((2, 3, 2))
    pos = np.zeros((2, N_POINTS, 2))
    jac = np.zeros((2, N_POINTS, 2, 3))
    acc_c = np.zeros((2, N_POINTS, 2))
    tau = np.zeros((2, 3))
    mm = np.zeros((3, 3))
    vec = np.zeros((3, 3))
    y = np.zeros(6)
    lmt = np.zeros((1, N_MUS_LEG))
    ma = np.zeros((2, N_MUS_LEG, 3))
    rates = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    zero = 0.0 * scale
    b = np.zeros((4, 2))
    for i in range(thetas.shape[0]):
        for j in range(phis.shape[0]):
            th = thetas[i]
            ph = phis[j]
            ok = True
            for r in range(4):
                for leg in range(2):
                    z[leg, 0], z[leg, 1] = initial_guess(th + leg * math.pi, ph, geo, txt, tyt)
                thd = rates[r, 0]
                phd = rates[r, 1]
                res = legs_kinematics_q(th, ph, ph, thd, phd, phd, geo, txt, tyt, com, z, zd, zdd_c, jz, pos, jac,
                                        acc_c)
                if not res < 1e-9:
                    ok = False
                    break
                # only the right leg (leg 0) contributes: zero the left leg's Jacobians
                for k in range(3):
                    jz[1, k, 0] = 0.0
                    jz[1, k, 1] = 0.0
                    zdd_c[1, k] = 0.0
                for p in range(N_POINTS):
                    for c in range(2):
                        acc_c[1, p, c] = 0.0
                        for k in range(3):
                            jac[1, p, c, k] = 0.0
                # the same argument types as in the right-hand side: one compiled specialisation
                bias = vec[VEC_BIAS]
                mass_and_bias(y[QD0:QD0 + N_Q], mass, inertia, zero, 1.0 if r == 0 else zero, tau, jz, zdd_c, jac,
                              acc_c, pos, mm, bias)
                b[r, 0] = bias[0]
                b[r, 1] = bias[2]
            if not ok:
                for v in range(out.shape[2]):
                    out[i, j, v] = np.nan
                continue
            for k in range(3):
                out[i, j, TV_Z + k] = z[0, k]
                out[i, j, TV_JZ + 2 * k] = jz[0, k, 0]
                out[i, j, TV_JZ + 1 + 2 * k] = jz[0, k, 1]
            out[i, j, TV_M] = mm[0, 0]
            out[i, j, TV_M + 1] = mm[0, 2]
            out[i, j, TV_M + 2] = mm[2, 2]
            for c in range(2):
                ctt = b[1, c]
                cpp = b[2, c]
                out[i, j, TV_BV + 3 * c] = ctt
                out[i, j, TV_BV + 1 + 3 * c] = b[3, c] - ctt - cpp
                out[i, j, TV_BV + 2 + 3 * c] = cpp
                out[i, j, TV_G + c] = b[0, c]
            for leg in range(1):  # loop variables, not literals: the right-hand side's specialisation
                mtu_length_and_moment_arms_into(hcodes, coefs, scale, z[leg, 0], z[leg, 1], z[leg, 2], lmt, 0,
                                                leg * N_MUS_LEG, ma, leg)
            for m in range(N_MUS_LEG):
                out[i, j, TV_LMT + m] = lmt[0, m]
                for k in range(3):
                    out[i, j, TV_R + 3 * m + k] = ma[0, m, k]


def build_leg_table(cm_args, /, *, grid: TableGrid = DEFAULT_GRID) -> LegTable:
    """Tabulate the leg geometry of a packed model.

    Parameters
    ----------
    cm_args : tuple
        ``(geo, tx_table, ty_table, com_local, mass, inertia, sc, horner_codes, coefficients)``, the first
        arrays of the model bundle :meth:`cyclecli.model.simulate.CompiledModel.bundle`.
    grid : TableGrid, keyword-only

    Returns
    -------
    LegTable
    """
    from scipy.interpolate import CubicSpline

    geo, txt, tyt, com, mass, inertia, sc, hcodes, coefs = cm_args[:9]
    theta, phi = grid.nodes_rad()
    exact = np.empty((theta.size, phi.size, NV))
    node_values(theta, phi, geo, txt, tyt, com, mass, inertia, hcodes, coefs, float(sc[SC_SCALE]), exact)
    # rows of phi where a node is not closable are cut off the ends of the range
    bad = np.isnan(exact).any(axis=(0, 2))
    keep = np.flatnonzero(~bad)
    if keep.size < 4 or not np.all(np.diff(keep) == 1):
        raise ValueError("the leg loop cannot be closed over a contiguous pedal-angle range of the table")
    phi = phi[keep]
    exact = exact[:, keep]
    dt = float(theta[1] - theta[0])
    dp = float(phi[1] - phi[0])
    th_ext = np.append(theta, 2 * math.pi)
    per = np.concatenate([exact, exact[:1]], axis=0)
    d_t = CubicSpline(th_ext, per, axis=0, bc_type="periodic")(th_ext, 1)
    d_p = CubicSpline(phi, per, axis=1)(phi, 1)
    d_tp = CubicSpline(phi, d_t, axis=1)(phi, 1)
    nodes = np.ascontiguousarray(np.stack([per, d_t * dt, d_p * dp, d_tp * dt * dp], axis=2))
    g = np.array([theta.size, dt, phi[0], dp, phi.size], dtype=float)
    return LegTable(nodes=nodes, grid=g)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def interpolate_leg(nodes, grid, theta, phi, out, leg):
    """Tensor-product cubic spline of the tabulated values at ``(theta, phi)`` into ``out[leg, :]``.

    Returns False (``out`` untouched) when ``phi`` is outside the table.
    """
    dt = grid[TG_DTHETA]
    u = theta / dt
    fi = math.floor(u)
    u -= fi
    n_t = int(grid[TG_N_THETA])
    i = int(fi) % n_t
    v = (phi - grid[TG_PHI0]) / grid[TG_DPHI]
    if not (v >= 0.0 and v < grid[TG_N_PHI] - 1.0):
        return False
    fj = math.floor(v)
    v -= fj
    j = int(fj)
    # cubic Hermite basis on the unit cell: values at 0, 1 and derivatives at 0, 1
    u2 = u * u
    u3 = u2 * u
    v2 = v * v
    v3 = v2 * v
    hu0 = 1.0 - 3.0 * u2 + 2.0 * u3
    hu1 = 3.0 * u2 - 2.0 * u3
    gu0 = u - 2.0 * u2 + u3
    gu1 = u3 - u2
    hv0 = 1.0 - 3.0 * v2 + 2.0 * v3
    hv1 = 3.0 * v2 - 2.0 * v3
    gv0 = v - 2.0 * v2 + v3
    gv1 = v3 - v2
    nv = out.shape[1]
    for k in range(nv):
        out[leg, k] = 0.0
    for a in range(2):
        hu = hu0 if a == 0 else hu1
        gu = gu0 if a == 0 else gu1
        for b in range(2):
            hv = hv0 if b == 0 else hv1
            gv = gv0 if b == 0 else gv1
            w0 = hu * hv
            w1 = gu * hv
            w2 = hu * gv
            w3 = gu * gv
            ii = i + a
            jj = j + b
            for k in range(nv):
                out[leg, k] += (w0 * nodes[ii, jj, 0, k] + w1 * nodes[ii, jj, 1, k] + w2 * nodes[ii, jj, 2, k]
                                + w3 * nodes[ii, jj, 3, k])
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def interpolate_legs(nodes, grid, theta, phi_r, phi_l, out):
    """:func:`interpolate_leg` of the right leg at ``(theta, phi_r)`` into ``out[0]`` and of the left leg at
    ``(theta + pi, phi_l)`` into ``out[1]``; False if either is outside the table.
    """
    for leg in range(2):  # a loop variable, not a literal leg index: one compiled specialisation
        th = theta if leg == 0 else theta + math.pi
        ph = phi_r if leg == 0 else phi_l
        if not interpolate_leg(nodes, grid, th, ph, out, leg):
            return False
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def tabulated_kinematics(tv, theta_d, phi_l_d, phi_r_d, z, zd, jz):
    """Joint angles, loop Jacobians and joint rates of both legs from interpolated values ``tv`` (2, NV)."""
    for leg in range(2):
        phd = phi_r_d if leg == 0 else phi_l_d
        for k in range(3):
            z[leg, k] = tv[leg, TV_Z + k]
            jz[leg, k, 0] = tv[leg, TV_JZ + 2 * k]
            jz[leg, k, 1] = tv[leg, TV_JZ + 1 + 2 * k]
            zd[leg, k] = jz[leg, k, 0] * theta_d + jz[leg, k, 1] * phd


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def tabulated_mass_and_bias(tv, qd, crank_inertia, gravity, tau, jz, mm, bias):
    """:func:`cyclecli.model.dynamics.mass_and_bias` from interpolated values ``tv`` (2, NV)."""
    for i in range(3):
        bias[i] = 0.0
        for j in range(3):
            mm[i, j] = 0.0
    mm[Q_THETA, Q_THETA] = crank_inertia
    td = qd[Q_THETA]
    for leg in range(2):
        ip = Q_PHI_R if leg == 0 else Q_PHI_L
        pd = qd[ip]
        for i in range(3):
            bias[Q_THETA] += jz[leg, i, 0] * tau[leg, i]
            bias[ip] += jz[leg, i, 1] * tau[leg, i]
        mm[Q_THETA, Q_THETA] += tv[leg, TV_M]
        mm[Q_THETA, ip] += tv[leg, TV_M + 1]
        mm[ip, Q_THETA] += tv[leg, TV_M + 1]
        mm[ip, ip] += tv[leg, TV_M + 2]
        bias[Q_THETA] += (tv[leg, TV_BV] * td * td + tv[leg, TV_BV + 1] * td * pd + tv[leg, TV_BV + 2] * pd * pd
                    + gravity * tv[leg, TV_G])
        bias[ip] += (tv[leg, TV_BV + 3] * td * td + tv[leg, TV_BV + 4] * td * pd + tv[leg, TV_BV + 5] * pd * pd
                     + gravity * tv[leg, TV_G + 1])
