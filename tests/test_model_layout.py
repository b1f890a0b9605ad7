"""The packed-vector layouts of cyclecli.model.layout: each defined once, consistent with the code that fills them."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cyclecli.conventions import EXCITATION_GROUPS
from cyclecli.model import layout as LY
from cyclecli.model.excitation import ExcitationPattern
from cyclecli.model.model import load_model
from cyclecli.model.rhs import RightHandSide
from cyclecli.model.simulate import compile_model, initial_state
from cyclecli.optimize.problem import parameter_names


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_state_slices_tile_the_state_vector():
    covered = np.zeros(LY.N_STATE, dtype=int)
    for sl in (LY.StateLayout.q, LY.StateLayout.qd, LY.StateLayout.fiber_length, LY.StateLayout.activation):
        covered[sl] += 1
    assert np.all(covered == 1) and LY.StateLayout.size == LY.N_STATE == 66


def test_named_indices_match_the_name_tables():
    assert [LY.SC[n] for n in LY.SC_FIELDS] == list(range(LY.N_SC))
    assert (LY.SC_TAU_ACT, LY.SC_RAMP_RAD, LY.SC_ANKLE_K) == (LY.SC["tau_act"], LY.SC["ramp_rad"], LY.SC["ankle_k"])
    # the kernels index the joint damping, springs and rest angles as consecutive hip, knee, ankle entries
    assert LY.SC_FIELDS[LY.SC_DAMP_HIP:LY.SC_DAMP_HIP + 3] == ("damp_hip", "damp_knee", "damp_ankle")
    assert LY.SC_FIELDS[LY.SC_K0:LY.SC_K0 + 3] == ("k_hip", "k_knee", "k_ankle")
    assert LY.SC_FIELDS[LY.SC_Z00:LY.SC_Z00 + 3] == ("z0_hip", "z0_knee", "z0_ankle")
    assert LY.REC_CORE[LY.REC_JOINT:LY.REC_JOINT + 3] == ["hip_R", "knee_R", "ankle_R"]
    assert LY.REC_CORE[LY.REC_FORCE:LY.REC_FORCE + 4] == ["fx_R", "fy_R", "fx_L", "fy_L"]
    assert LY.REC_CORE[LY.REC_ACC + 6:LY.REC_ACC + 8] == ["pedal_acc_x", "pedal_acc_y"]
    assert LY.REC_MUS_MT_VELOCITY + LY.N_MUS == LY.NREC_FULL
    # the leg-table fields tile the node values
    edges = sorted(LY.TV_FIELDS.values())
    assert edges[0][0] == 0 and edges[-1][1] == LY.NV
    assert all(a[1] == b[0] for a, b in zip(edges, edges[1:], strict=False))


def test_parameter_vector_layout_is_the_one_patterns_and_the_optimiser_use():
    x = np.arange(LY.N_PARAMS, dtype=float) / 100.0
    p = ExcitationPattern.from_vector(x)
    assert p.onset_deg == tuple(x[LY.P_ONSET:LY.P_ONSET + LY.N_GROUPS])
    assert p.magnitude == tuple(x[LY.P_MAGNITUDE:LY.P_MAGNITUDE + LY.N_GROUPS])
    np.testing.assert_array_equal(p.to_vector(), x)
    names = parameter_names()
    assert names[LY.P_OFFSET + 2] == f"{EXCITATION_GROUPS[2]}.offset_deg"
    assert len(names) == LY.N_PARAMS


def test_public_right_hand_side_is_consistent_with_the_state_layout(model):
    cm = compile_model(model)
    pat = ExcitationPattern.from_groups({g: (0.0, 180.0, 0.5) for g in EXCITATION_GROUPS})
    y0 = initial_state(model, pat, compiled=cm)
    f = RightHandSide(cm, pat, y0=y0)
    dy = f(0.0, y0)
    assert f.residual_m < 1e-9
    # q' is the rate part of the state; the fibres start at equilibrium, so they move with the musculotendon
    np.testing.assert_array_equal(dy[LY.StateLayout.q], y0[LY.StateLayout.qd])
    assert np.all(np.isfinite(dy))
    # activations start equal to the excitations (NH98 eq. 2: da/dt = 0 when a = u)
    np.testing.assert_allclose(dy[LY.StateLayout.activation], 0.0, atol=1e-12)


def test_default_path_neither_imports_nor_compiles_the_experimental_integrators():
    # a fresh process: the other tests of this session import the experimental module
    code = ("import sys\n"
            "from cyclecli.model.batch import simulate_batch\n"
            "from cyclecli.model.excitation import ExcitationPattern\n"
            "from cyclecli.model.model import load_model\n"
            "from cyclecli.model.simulate import simulate\n"
            "m, p = load_model(), ExcitationPattern.silent()\n"
            "assert simulate(m, p, revolutions=1, integrator='rk4').ok\n"
            "simulate_batch(m, p.to_vector()[None, :], revolutions=1)\n"
            "assert 'cyclecli.model.experimental' not in sys.modules\n"
            # nor the fibre-stiffness kernels that only ROS2 / ETDRK4 read
            "assert 'cyclecli.model.musculotendon.experimental' not in sys.modules\n"
            "assert 'reference_kinematics' not in sys.modules\n")
    # subprocess.run kills and waits for the child on any exception; no timeout: a cold numba cache compiles
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
