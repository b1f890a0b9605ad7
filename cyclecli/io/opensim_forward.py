"""Forward simulation of the exported model in OpenSim, from cyclecli's state and excitations (validation).

Used by ``bench/compare_opensim.py`` and ``tests/test_opensim_export.py``; needs the ``opensim`` package. The
model is exported with the activation constants of the pattern (:func:`cyclecli.io.opensim.
schutte_activation_constants`), the initial state is cyclecli's at the start of a revolution (coordinates and
speeds of both legs and the crank, each component muscle starting at its actuator's activation and fibre
length) and the controls are cyclecli's recorded excitations, held piecewise constant between its steps.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class ForwardComparison:
    """OpenSim's forward simulation of one revolution against cyclecli's.

    Attributes
    ----------
    time_s : ndarray
        Output times (OpenSim's reporter, the span of cyclecli's revolution).
    rms : dict
        RMS differences: ``crank_angle_deg``, ``cadence_rpm``, ``hip_flexion_deg``, ``knee_flexion_deg``,
        ``ankle_dorsiflexion_deg`` (right leg), ``muscle_force_N`` (over the 30 actuators and all times) and
        ``muscle_force_N_by_actuator`` (dict).
    opensim_wall_s, cyclecli_wall_s : float
        Wall time of OpenSim's integration of the revolution and of cyclecli's simulation of the same
        revolution from the same state (same process, one after the other).
    opensim, cyclecli : dict
        The compared series.
    """

    time_s: np.ndarray
    rms: dict
    opensim_wall_s: float
    cyclecli_wall_s: float
    opensim: dict
    cyclecli: dict


def _rms(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def compare_one_revolution(model, pattern, /, *, revolution: int = 4, accuracy: float = 1e-6,
                           report_dt_s: float = 0.005) -> ForwardComparison:
    """Simulate ``revolution`` with cyclecli, then the same revolution in OpenSim from cyclecli's state.

    Parameters
    ----------
    model : BicycleRiderModel
    pattern : ExcitationPattern
    revolution : int
        Which revolution (1-based) to compare; cyclecli simulates up to its end.
    accuracy : float
        OpenSim integrator accuracy.
    report_dt_s : float
        Interval of the compared samples.
    """
    import opensim as osim

    from cyclecli.io.opensim import component_names, leg_angles, leg_model_xml
    from cyclecli.model.musclegeometry import load_muscle_geometry
    from cyclecli.model.simulate import simulate

    res = simulate(model, pattern, revolutions=revolution)
    h = res.history
    t_all = np.asarray(res.time_s, dtype=float)
    theta = np.asarray(h["theta"], dtype=float)
    k0 = int(np.searchsorted(theta - theta[0], 2 * math.pi * (revolution - 1)))
    t0, t1 = float(t_all[k0]), float(t_all[-1])
    geo = load_muscle_geometry(model.muscle_file)
    names = component_names(geo, side="r"), component_names(geo, side="l")
    mags = np.asarray(pattern.magnitude, dtype=float)
    from cyclecli.conventions import EXCITATION_GROUPS, MUSCLE_GROUPS

    act_mag = np.array([mags[EXCITATION_GROUPS.index(g)] for g in MUSCLE_GROUPS])
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "bicycle_rider.osim"
        f.write_text(leg_model_xml(model, excitation_magnitudes=act_mag))
        m = osim.Model(str(f))
    # controls: cyclecli's excitations, piecewise constant between its steps
    pc = osim.PrescribedController()
    muscles = m.getMuscles()
    sel = slice(k0, None)
    tt = t_all[sel] - t0
    keep = np.r_[True, np.diff(tt) > 0]
    tt = tt[keep]
    for s_idx, side_names in enumerate(names):
        for i, comps in enumerate(side_names):
            u = np.asarray(h["excitation"][sel, s_idx * 15 + i])[keep]
            for c in comps:
                pc.addActuator(muscles.get(c))
                fn = osim.PiecewiseConstantFunction()
                for x, y in zip(tt, u, strict=True):
                    fn.addPoint(float(x), float(y))
                pc.prescribeControlForActuator(c, fn)
    m.addController(pc)
    s = m.initSystem()
    cs = m.getCoordinateSet()
    th0 = float(theta[k0])
    zr = leg_angles(model, np.array([th0]), np.array([h["phi_R"][k0]]))[0]
    zl = leg_angles(model, np.array([th0 + math.pi]), np.array([h["phi_L"][k0]]))[0]
    cs.get("crank_angle").setValue(s, -th0, False)
    for side, z in (("r", zr), ("l", zl)):
        cs.get(f"hip_flexion_{side}").setValue(s, float(z[0]), False)
        cs.get(f"knee_angle_{side}").setValue(s, float(-z[1]), False)
        cs.get(f"ankle_angle_{side}").setValue(s, float(z[2]), False)
    # speeds: crank from the state, right leg from the recorded loop rates, left leg solved by OpenSim's
    # velocity projection from the crank speed (the constraints fix it)
    cs.get("crank_angle").setSpeedValue(s, float(-h["theta_d"][k0]))
    for c, key, sign in (("hip_flexion_r", "hip_d_R", 1.0), ("knee_angle_r", "knee_d_R", -1.0),
                         ("ankle_angle_r", "ankle_d_R", 1.0)):
        cs.get(c).setSpeedValue(s, float(sign * h[key][k0]))
    dt = 1e-6
    zl2 = leg_angles(model, np.array([th0 + math.pi + dt * h["theta_d"][k0]]),
                      np.array([h["phi_L"][k0] + dt * h["phi_L_d"][k0]]))[0]
    for c, j, sign in (("hip_flexion_l", 0, 1.0), ("knee_angle_l", 1, -1.0), ("ankle_angle_l", 2, 1.0)):
        cs.get(c).setSpeedValue(s, float(sign * (zl2[j] - zl[j]) / dt))
    for s_idx, side_names in enumerate(names):
        for i, comps in enumerate(side_names):
            for c in comps:
                muscles.get(c).setStateVariableValue(s, "activation", float(h["activation"][k0, s_idx * 15 + i]))
    # the components of a lumped actuator start in equilibrium (cyclecli has one fibre for the actuator, not
    # one per component); single-component actuators start at cyclecli's fibre length
    m.equilibrateMuscles(s)
    for s_idx, side_names in enumerate(names):
        for i, comps in enumerate(side_names):
            if len(comps) == 1:
                muscles.get(comps[0]).setStateVariableValue(s, "fiber_length",
                                                            float(h["fiber_length_m"][k0, s_idx * 15 + i]))
    s.setTime(0.0)
    m.realizeVelocity(s)
    manager = osim.Manager(m)
    manager.setIntegratorAccuracy(accuracy)
    manager.initialize(s)
    w0 = time.perf_counter()
    times = np.arange(0.0, t1 - t0, report_dt_s)
    out = {"crank_angle_deg": [], "cadence_rpm": [], "hip_flexion_deg": [], "knee_flexion_deg": [],
           "ankle_dorsiflexion_deg": [], "muscle_force_N": []}
    weights = geo.weights
    for t in times:
        st = manager.integrate(float(t)) if t > 0 else s
        m.realizeDynamics(st)
        out["crank_angle_deg"].append(-math.degrees(cs.get("crank_angle").getValue(st)))
        out["cadence_rpm"].append(-cs.get("crank_angle").getSpeedValue(st) * 60 / (2 * math.pi))
        out["hip_flexion_deg"].append(math.degrees(cs.get("hip_flexion_r").getValue(st)))
        out["knee_flexion_deg"].append(-math.degrees(cs.get("knee_angle_r").getValue(st)))
        out["ankle_dorsiflexion_deg"].append(math.degrees(cs.get("ankle_angle_r").getValue(st)))
        forces = []
        for side_names in names:
            for comps in side_names:
                forces.append(sum(muscles.get(c).getTendonForce(st) for c in comps))
        out["muscle_force_N"].append(forces)
    opensim_wall = time.perf_counter() - w0
    osm = {k: np.asarray(v, dtype=float) for k, v in out.items()}
    del weights
    # cyclecli on the same times; and its wall time for the same revolution from the same state
    tc = t_all[sel][keep] - t0
    cy = {"crank_angle_deg": np.degrees(np.interp(times, tc, theta[sel][keep])),
          "cadence_rpm": np.interp(times, tc, np.asarray(h["theta_d"])[sel][keep]) * 60 / (2 * math.pi),
          "hip_flexion_deg": np.degrees(np.interp(times, tc, np.asarray(h["hip_R"])[sel][keep])),
          "knee_flexion_deg": np.degrees(np.interp(times, tc, np.asarray(h["knee_R"])[sel][keep])),
          "ankle_dorsiflexion_deg": np.degrees(np.interp(times, tc, np.asarray(h["ankle_R"])[sel][keep])),
          "muscle_force_N": np.stack([np.interp(times, tc, np.asarray(h["force_N"])[sel, j][keep])
                                      for j in range(30)], axis=1)}
    initial = np.asarray(res.state[k0], dtype=float)
    w0 = time.perf_counter()
    simulate(model, pattern, revolutions=1, initial=initial)
    cyclecli_wall = time.perf_counter() - w0
    rms = {k: _rms(osm[k], cy[k]) for k in cy}
    from cyclecli.conventions import MUSCLE_NAMES

    labels = [f"{n}_r" for n in MUSCLE_NAMES] + [f"{n}_l" for n in MUSCLE_NAMES]
    rms["muscle_force_N_by_actuator"] = {lab: _rms(osm["muscle_force_N"][:, j], cy["muscle_force_N"][:, j])
                                         for j, lab in enumerate(labels)}
    return ForwardComparison(time_s=times, rms=rms, opensim_wall_s=opensim_wall, cyclecli_wall_s=cyclecli_wall,
                             opensim=osm, cyclecli=cy)
