"""Generate ``tests/data/schutte1993_opensim_reference.csv`` and ``tests/data/schutte1993_opensim_curves.json``.

Needs ``opensim`` (``pip install opensim``, 4.5 or later; made with 4.6). OpenSim's Python bindings do not
expose ``Schutte1993Muscle_Deprecated``, so the script writes a one-muscle model file (a slider joint; the
musculotendon runs from the ground origin to the slider body, so its length is the slider coordinate) and lets
OpenSim's object registry create the muscle with its default curves. It records:

* the default curve knots (active force-length, passive force-length, tendon force-strain SimmSplines) and the
  scalar properties (damping, time_scale), to check that the package data hold OpenSim's numbers;
* ``state`` rows: for given musculotendon length, fibre length and activation, the tendon force and the fibre
  velocity that OpenSim's ``computeActuation`` returns (the force-length-velocity relation with damping);
* ``isometric`` rows: ``computeEquilibrium`` (OpenSim's ``computeIsometricForce``, force tolerance 0.01 N):
  fibre length and tendon force in static equilibrium.

Muscles: four rows of Neptune & Hull (1998) Table 1 (soleus, RF, BF-short, VAS-2), pennated and not.

Run (writes atomically; about 10 s)::

    python3 bench/opensim_schutte1993_reference.py
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import tempfile
from pathlib import Path

logger = logging.getLogger(__name__)

OUT_DIR = Path(__file__).resolve().parents[1] / "tests" / "data"

MUSCLES = {  # NH98 Table 1: F0 (N), l_o (m), l_Ts (m), pennation (deg)
    "soleus": (3549.0, 0.030, 0.268, 25.0),
    "rectus_femoris": (974.0, 0.084, 0.346, 5.0),
    "biceps_femoris_short": (502.0, 0.173, 0.100, 23.0),
    "vastus_intermedius": (2125.0, 0.087, 0.157, 3.0),
}
FIBER_LENGTHS_NORM = (0.6, 0.8, 0.95, 1.0, 1.1, 1.25, 1.4)
TENDON_STRAINS = (0.0, 0.005, 0.012, 0.02, 0.03, 0.04)
ACTIVATIONS = (0.0, 0.3, 1.0)
ISOMETRIC_FIBER_LENGTHS_NORM = (0.7, 0.9, 1.0, 1.1, 1.3)

MODEL_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
<Model name="schutte1993_probe">
 <gravity>0 0 0</gravity>
 <BodySet><objects>
  <Body name="b"><mass>1</mass><mass_center>0 0 0</mass_center><inertia>1 1 1 0 0 0</inertia></Body>
 </objects></BodySet>
 <JointSet><objects>
  <SliderJoint name="s">
   <socket_parent_frame>ground_offset</socket_parent_frame><socket_child_frame>b_offset</socket_child_frame>
   <coordinates><Coordinate name="x"><default_value>0.3</default_value><range>-10 10</range></Coordinate>
   </coordinates>
   <frames>
    <PhysicalOffsetFrame name="ground_offset"><socket_parent>/ground</socket_parent>
     <translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>
    <PhysicalOffsetFrame name="b_offset"><socket_parent>/bodyset/b</socket_parent>
     <translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>
   </frames>
  </SliderJoint>
 </objects></JointSet>
 <ForceSet><objects>
  <Schutte1993Muscle_Deprecated name="m">
   <GeometryPath name="geometrypath"><PathPointSet><objects>
     <PathPoint name="p1"><socket_parent_frame>/ground</socket_parent_frame><location>0 0 0</location></PathPoint>
     <PathPoint name="p2"><socket_parent_frame>/bodyset/b</socket_parent_frame><location>0 0 0</location></PathPoint>
   </objects></PathPointSet></GeometryPath>
   <max_isometric_force>{f0}</max_isometric_force>
   <optimal_fiber_length>{lo}</optimal_fiber_length>
   <tendon_slack_length>{lts}</tendon_slack_length>
   <pennation_angle_at_optimal>{pen}</pennation_angle_at_optimal>
  </Schutte1993Muscle_Deprecated>
 </objects></ForceSet>
</Model></OpenSimDocument>
"""


def _model(osim, tmp: Path, f0, lo, lts, pen_rad):
    path = tmp / "probe.osim"
    path.write_text(MODEL_XML.format(f0=f0, lo=lo, lts=lts, pen=pen_rad), encoding="utf-8")
    model = osim.Model(str(path))
    state = model.initSystem()
    return model, state, model.getMuscles().get(0)


def _spline_knots(osim, muscle, prop):
    f = osim.SimmSpline.safeDownCast(muscle.getPropertyByName(prop).getValueAsObject())
    return {"x": [f.getX(i) for i in range(f.getSize())], "y": [f.getY(i) for i in range(f.getSize())]}


def generate():
    """Return (curves dict, list of row dicts) computed with OpenSim."""
    import opensim as osim

    rows = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        curves = None
        for name, (f0, lo, lts, pen_deg) in MUSCLES.items():
            pen = math.radians(pen_deg)
            model, s, mus = _model(osim, tmp, f0, lo, lts, pen)
            if curves is None:
                curves = {
                    "opensim_version": osim.GetVersion(),
                    "active_force_length_curve": _spline_knots(osim, mus, "active_force_length_curve"),
                    "passive_force_length_curve": _spline_knots(osim, mus, "passive_force_length_curve"),
                    "passive_force_length_curve_is_default": bool(
                        mus.getPropertyByName("passive_force_length_curve").getValueIsDefault()),
                    "tendon_force_length_curve": _spline_knots(osim, mus, "tendon_force_length_curve"),
                    "damping": float(mus.getPropertyByName("damping").toString()),
                    "time_scale": float(mus.getPropertyByName("time_scale").toString()),
                }
            coord = model.getCoordinateSet().get(0)
            h = lo * math.sin(pen)
            for ln in FIBER_LENGTHS_NORM:
                lm = ln * lo
                x_along = math.sqrt(max(lm * lm - h * h, 0.0))
                for strain in TENDON_STRAINS:
                    lmt = x_along + lts * (1.0 + strain)
                    for a in ACTIVATIONS:
                        coord.setValue(s, lmt)
                        mus.setActivation(s, a)
                        model.setStateVariableValue(s, "/forceset/m/fiber_length", lm)
                        model.realizeAcceleration(s)
                        rows.append({"kind": "state", "muscle": name, "peak_isometric_force_N": f0,
                                     "optimal_fiber_length_m": lo, "tendon_slack_length_m": lts,
                                     "pennation_at_optimal_deg": pen_deg, "activation": a, "mt_length_m": lmt,
                                     "fiber_length_m": lm, "tendon_force_N": mus.getTendonForce(s),
                                     "fiber_velocity_m_s": model.getStateVariableDerivativeValue(
                                         s, "/forceset/m/fiber_length")})
            for ln in ISOMETRIC_FIBER_LENGTHS_NORM:
                for a in (0.05, 0.5, 1.0):
                    # an MT length that puts the fibre near ln l_o with a moderately strained tendon
                    lmt = math.sqrt(max((ln * lo) ** 2 - h * h, 0.0)) + lts * (1.0 + 0.02 * a)
                    coord.setValue(s, lmt)
                    mus.setActivation(s, a)
                    mus.computeEquilibrium(s)
                    model.realizeDynamics(s)
                    rows.append({"kind": "isometric", "muscle": name, "peak_isometric_force_N": f0,
                                 "optimal_fiber_length_m": lo, "tendon_slack_length_m": lts,
                                 "pennation_at_optimal_deg": pen_deg, "activation": a, "mt_length_m": lmt,
                                 "fiber_length_m": mus.getFiberLength(s), "tendon_force_N": mus.getTendonForce(s),
                                 "fiber_velocity_m_s": float("nan")})
    return curves, rows


def main(argv=None) -> int:
    """Write the two reference files (atomically)."""
    from cyclecli.io.atomic import write_text_atomic

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=OUT_DIR)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    curves, rows = generate()
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    header = (f"# made by bench/opensim_schutte1993_reference.py with OpenSim {curves['opensim_version']}: "
              "Schutte1993Muscle_Deprecated with default curves\n")
    write_text_atomic(args.out_dir / "schutte1993_opensim_reference.csv", header + buf.getvalue())
    write_text_atomic(args.out_dir / "schutte1993_opensim_curves.json", json.dumps(curves, indent=1) + "\n")
    logger.info("wrote %d rows to %s", len(rows), args.out_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
