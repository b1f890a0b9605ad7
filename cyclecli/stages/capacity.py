"""The ``capacity`` stage: targets -> the model's moment capacity at the targets' mean kinematics.

At the targets' crank-angle grid and mean pedal angle, at the bike fit the optimiser would ride (the targets'
``bike_fit`` by default, :mod:`cyclecli.model.bikefit`) and at the cadence the optimiser would keep (the one the
targets record, else the model file's: :func:`cyclecli.model.conditions.resolve_conditions`), the core
(:mod:`cyclecli.model.capacity`) computes per joint
and crank angle the largest extensor and flexor moment the right leg's muscles can produce (isometric and at the
cycle's musculotendon velocity), the passive moment of the muscles, the moment that unweights the pedal and the
model's moment for the subjects' mean pedal force. Beside them the subjects' mean +- SD joint moments.
Shortfalls (a demand beyond the capacity) are logged as warnings, one line per joint and crank-angle range, and
written with the muscles that limit them. Files: :mod:`cyclecli.io.capacity` and the figure ``capacity.png/.pdf``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

import numpy as np
import pandas as pd

from cyclecli.claim import claims_out_dir
from cyclecli.conventions import MUSCLE_NAMES
from cyclecli.errors import UserInputError
from cyclecli.model.bikefit import BikeFitSource

logger = logging.getLogger(__name__)

DEMANDS = ("target", "unweighting")
"""Demanded moments checked against the capacity: the subjects' mean joint moments and the unweighting moments."""

WARNING_ROUTE = "shortening"
"""The route whose shortfalls are logged as warnings (the muscles at the cycle's velocity; isometric is an upper
bound and is in the shortfall table too)."""

LIMITING_MUSCLES = 3
"""Muscles named per shortfall on each side (the largest contributors at the worst sample)."""


@dataclasses.dataclass(frozen=True)
class CapacityConfig:
    """Settings of the stage (the options of ``cyclecli capacity``).

    Attributes
    ----------
    model : str, optional
        Model TOML file; default the shipped model (its muscle parameter set and data file are used).
    cadence_rpm : float, optional
        Crank cadence of the check; default the cadence the targets record (as ``optimize`` rides it; 90 rpm
        for the sample data), else the model file's.
    bike_fit : BikeFitSource
        ``targets`` (default, what ``cyclecli optimize`` rides) or ``model`` (the model file's ``[bicycle]``).
    force : bool
        Replace the files of an earlier run in the output folder (otherwise refused).
    """

    model: str | None = dataclasses.field(default=None, metadata={"path": True})
    cadence_rpm: float | None = None
    bike_fit: BikeFitSource = BikeFitSource.TARGETS
    force: bool = False

    def __post_init__(self):
        if self.cadence_rpm is not None and not (isinstance(self.cadence_rpm, (int, float))
                                                 and 10.0 <= float(self.cadence_rpm) <= 200.0):
            raise UserInputError(f"expected a cadence of 10 to 200 rpm, found {self.cadence_rpm!r}", key="cadence_rpm")


@dataclasses.dataclass(frozen=True, eq=False)
class CapacityResult:
    """What :func:`run_capacity` computed and wrote.

    Attributes
    ----------
    capacity : cyclecli.model.capacity.MomentCapacity
    crank_angle_deg : ndarray, shape (n,)
    target_mean_Nm, target_sd_Nm : ndarray, shape (n, 3)
        The subjects' joint moments (hip, knee, ankle), positive in extension.
    pedal_force_moment_Nm : ndarray, shape (n, 3)
        The model's joint moments for the subjects' mean pedal force.
    shortfalls : pandas.DataFrame
        One row per shortfall (route, demand, joint, side, range, worst excess, limiting muscles).
    joints, muscles, pedal : pandas.DataFrame
        The tables written as ``capacity.parquet``, ``capacity_muscles.parquet`` and ``capacity_pedal.csv``.
    bike_fit : cyclecli.model.bikefit.BikeFit
    cadence_rpm : float
    paths : tuple of Path
    out_dir : Path
    """

    capacity: object
    crank_angle_deg: np.ndarray
    target_mean_Nm: np.ndarray
    target_sd_Nm: np.ndarray
    pedal_force_moment_Nm: np.ndarray
    shortfalls: pd.DataFrame
    joints: pd.DataFrame
    muscles: pd.DataFrame
    pedal: pd.DataFrame
    bike_fit: object
    cadence_rpm: float
    paths: tuple
    out_dir: Path


@claims_out_dir
def run_capacity(inputs, /, *, out_dir, config: CapacityConfig | None = None) -> CapacityResult:
    """Compute the moment capacity at the mean kinematics of the targets ``inputs`` and write the files.

    Parameters
    ----------
    inputs : path-like
        Output folder of ``cyclecli inverse-dynamics`` (``targets.parquet``) or the targets file.
    out_dir : path-like
    config : CapacityConfig, optional

    Raises
    ------
    UserInputError
        Missing or bad targets or model file, a bike fit the leg cannot ride, or earlier results in ``out_dir``
        without ``force``.
    """
    from cyclecli.io.capacity import existing_capacity_files
    from cyclecli.io.targets import read_targets
    from cyclecli.model.bikefit import resolve_bike_fit
    from cyclecli.model.capacity import JOINTS, Route, cycle_kinematics, moment_capacity
    from cyclecli.model.conditions import resolve_conditions
    from cyclecli.model.model import DEFAULT_MODEL_FILE, load_model
    from cyclecli.model.simulate import compile_model
    from cyclecli.model.tabulation import Geometry

    config = CapacityConfig() if config is None else config
    if not Path(inputs).exists():
        raise UserInputError("targets folder or file not found (the output of cyclecli inverse-dynamics)",
                             path=inputs)
    targets = read_targets(inputs)
    out = Path(out_dir)
    earlier = existing_capacity_files(out)
    if earlier and not config.force:
        raise UserInputError(f"holds the results of an earlier run ({', '.join(p.name for p in earlier)}): use "
                             "another --out, or --force to replace them", path=out)
    model = load_model(config.model)
    fit = resolve_bike_fit(model, source=config.bike_fit, targets_fit=targets.bike_fit)
    try:
        model = model.with_bike_fit(hip_x_m=fit.hip_x_m, hip_y_m=fit.hip_y_m, crank_length_m=fit.crank_length_m)
    except UserInputError as exc:
        raise UserInputError(f"the model cannot ride the bike fit {fit.to_dict()}: {exc.detail}",
                             path=targets.path, key="bike_fit") from None
    cadence_rpm = resolve_conditions(model, targets_conditions=targets.conditions, targets_path=targets.path,
                                     cadence_rpm=config.cadence_rpm).cadence_rpm
    deg = np.asarray(targets.crank_angle_deg, dtype=float)
    n = deg.size
    if not np.allclose(deg, np.arange(n) * 360.0 / n, atol=1e-6):
        raise UserInputError(f"crank-angle grid must be 0, 360/n, ..., 360 - 360/n deg (n = {n})",
                             path=targets.path, key="crank_angle_deg")
    kin = cycle_kinematics(np.radians(deg), np.radians(targets.curve("pedal_angle")[0]),
                           cadence_rad_s=cadence_rpm * 2.0 * math.pi / 60.0)
    cm = compile_model(model, geometry=Geometry.EXACT)
    try:
        cap = moment_capacity(cm, kin)
    except ValueError as exc:
        raise UserInputError(f"at the bike fit {fit.to_dict()} with the targets' mean pedal angle: {exc}",
                             path=targets.path, key="bike_fit") from None
    mean = np.stack([targets.curve(f"{j}_moment")[0] for j in JOINTS], axis=-1)
    sd = np.stack([targets.curve(f"{j}_moment")[1] for j in JOINTS], axis=-1)
    force = np.stack([targets.curve("pedal_force_x")[0], targets.curve("pedal_force_y")[0]], axis=-1)
    pedal_moment = cap.moment_for_pedal_force(force)
    fy_mean, fy_sd = targets.curve("pedal_force_y")
    table = pd.concat([_shortfall_table(cap, deg, {"target": mean, "unweighting": cap.unweighting_Nm}),
                       _lift_shortfalls(cap, deg, fy_mean)], ignore_index=True)
    for row in table[table["route"] == WARNING_ROUTE].itertuples():
        if row.joint == "pedal":
            logger.warning("pedal Fy: the targets ask for more upward force than the muscles can produce at %s deg, "
                           "by up to %.1f N at %.1f deg (asked %.1f N, can %.1f N); largest gains: %s",
                           _range_text(row.start_deg, row.end_deg), row.worst_Nm, row.worst_at_deg, row.demand_Nm,
                           row.capacity_Nm, row.limiting_muscles)
            continue
        logger.warning("%s %s: %s moment beyond the %s capacity at %s deg, by up to %.1f N m at %.1f deg "
                       "(asked %.1f, can %.1f); limited by %s", row.joint, row.side, row.demand, row.side,
                       _range_text(row.start_deg, row.end_deg), row.worst_Nm, row.worst_at_deg, row.demand_Nm,
                       row.capacity_Nm, row.limiting_muscles)
    joints = _joint_table(cap, deg, mean, sd, pedal_moment)
    muscles = _muscle_table(cap, deg)
    pedal = _pedal_table(cap, deg, fy_mean, fy_sd)
    model_path = config.model or DEFAULT_MODEL_FILE
    meta = {"model": str(model_path), "muscle_file": str(model.muscle_file),
            "parameter_set": _name(model.tables.muscles.parameter_set), "bike_fit": fit.to_dict(),
            "cadence_rpm": cadence_rpm, "targets": str(targets.path), "routes": [r.value for r in Route]}
    paths = _write(out, joints, muscles, pedal, table, meta, cap, deg, mean, sd, pedal_moment, fit, cadence_rpm)
    return CapacityResult(capacity=cap, crank_angle_deg=deg, target_mean_Nm=mean, target_sd_Nm=sd,
                          pedal_force_moment_Nm=pedal_moment, shortfalls=table, joints=joints,
                          muscles=muscles, pedal=pedal, bike_fit=fit, cadence_rpm=cadence_rpm,
                          paths=tuple(paths), out_dir=out)


def _name(value) -> str:
    """An enum's value, or the text of anything else."""
    return str(getattr(value, "value", value))


def _range_text(start, end):
    """``a-b`` of a crank-angle range on the periodic grid; a range ending at 0 deg ends at 360."""
    if start == end:
        return f"{start:.0f}"
    return f"{start:.0f}-{360.0 if end == 0.0 else end:.0f}"


def _limiting(cap, route, joint_index, side, k):
    """The muscles that set the capacity at sample ``k``: the largest contributors on ``side`` (moment, l_M/l_o,
    moment arm, force) and the largest passive moments against it.
    """
    rc = cap.routes[route]
    m_full = rc.full.moment_Nm[k, :, joint_index]
    m_pas = rc.passive.moment_Nm[k, :, joint_index]
    sign = 1.0 if side == "extensor" else -1.0
    recruited = sign * m_full > 0.0
    parts = []
    order = np.argsort(-np.where(recruited, sign * m_full, -np.inf))[:LIMITING_MUSCLES]
    for i in order:
        if not recruited[i]:
            break
        arm_cm = 100.0 * abs(cap.leg.moment_arm_m[k, i, joint_index])
        parts.append(f"{MUSCLE_NAMES[i]} {abs(m_full[i]):.1f} N m (l {rc.full.fiber_length_norm[k, i]:.2f} l_o, "
                     f"r {arm_cm:.1f} cm, {rc.full.tendon_force_N[k, i]:.0f} N)")
    against = np.argsort(np.where(~recruited, sign * m_pas, np.inf))[:LIMITING_MUSCLES]
    opp = [f"{MUSCLE_NAMES[i]} {abs(m_pas[i]):.1f} N m (l {rc.passive.fiber_length_norm[k, i]:.2f} l_o)"
           for i in against if not recruited[i] and sign * m_pas[i] < -0.5]
    text = "; ".join(parts) if parts else "no muscle on this side"
    if opp:
        text += "; passive against: " + "; ".join(opp)
    return text


def _shortfall_table(cap, deg, demands: dict) -> pd.DataFrame:
    from cyclecli.model.capacity import JOINTS, shortfalls

    rows = []
    for route, rc in cap.routes.items():
        for name, demand in demands.items():
            for s in shortfalls(deg, demand, rc.extensor_Nm, rc.flexor_Nm, demand=name):
                k = int(np.argmin(np.abs(deg - s.worst_at_deg)))
                rows.append({"route": route.value, **dataclasses.asdict(s),
                             "limiting_muscles": _limiting(cap, route, JOINTS.index(s.joint), s.side, k)})
    cols = ["route", "joint", "side", "demand", "start_deg", "end_deg", "worst_Nm", "worst_at_deg", "demand_Nm",
            "capacity_Nm", "limiting_muscles"]
    return pd.DataFrame(rows, columns=cols)


def _lift_shortfalls(cap, deg, fy_mean) -> pd.DataFrame:
    """Rows of the shortfall table (joint ``pedal``, side ``lift``) where the subjects' mean Fy is above the
    largest Fy the muscles can produce, with the largest gains of the programme's sensitivities.
    """
    from cyclecli.model.capacity import periodic_runs

    rows = []
    for route, lift in cap.lifts.items():
        fy = lift.pedal_force_y_N
        excess = np.where(np.isfinite(fy), fy_mean - fy, np.inf)
        for run in periodic_runs(excess > 0.0):
            k = run[int(np.argmax(excess[run]))]
            gains = [(f"{MUSCLE_NAMES[i]} stronger", lift.strength_gain_N[k, i]) for i in range(len(MUSCLE_NAMES))]
            gains += [(f"{MUSCLE_NAMES[i]} not passive", lift.passive_gain_N[k, i]) for i in range(len(MUSCLE_NAMES))]
            gains = sorted((g for g in gains if np.isfinite(g[1]) and g[1] > 0.5), key=lambda g: -g[1])
            text = "; ".join(f"{name} +{v:.0f} N" for name, v in gains[:2 * LIMITING_MUSCLES]) or "none"
            rows.append({"route": route.value, "joint": "pedal", "side": "lift", "demand": "target_fy",
                         "start_deg": float(deg[run[0]]), "end_deg": float(deg[run[-1]]),
                         "worst_Nm": float(excess[k]), "worst_at_deg": float(deg[k]),
                         "demand_Nm": float(fy_mean[k]), "capacity_Nm": float(fy[k]), "limiting_muscles": text})
    return pd.DataFrame(rows, columns=["route", "joint", "side", "demand", "start_deg", "end_deg", "worst_Nm",
                                       "worst_at_deg", "demand_Nm", "capacity_Nm", "limiting_muscles"])


def _pedal_table(cap, deg, fy_mean, fy_sd) -> pd.DataFrame:
    cols = {"crank_angle_deg": deg}
    for route, lift in cap.lifts.items():
        cols[f"max_pedal_force_y_{route.value}_N"] = lift.pedal_force_y_N
        cols[f"pedal_force_x_at_max_{route.value}_N"] = lift.pedal_force_x_N
        cols[f"exact_max_pedal_force_y_{route.value}_N"] = lift.exact_pedal_force_N[:, 1]
    cols["target_pedal_force_y_mean_N"] = np.asarray(fy_mean, dtype=float)
    cols["target_pedal_force_y_sd_N"] = np.asarray(fy_sd, dtype=float)
    return pd.DataFrame(cols)


def _joint_table(cap, deg, mean, sd, pedal_moment) -> pd.DataFrame:
    from cyclecli.model.capacity import JOINTS, Route

    iso, sh = cap.routes[Route.ISOMETRIC], cap.routes[Route.SHORTENING]
    frames = []
    for j, joint in enumerate(JOINTS):
        frames.append(pd.DataFrame({
            "joint": joint, "crank_angle_deg": deg,
            "joint_angle_deg": np.degrees(cap.leg.joint_angle_rad[:, j]),
            "joint_velocity_deg_s": np.degrees(cap.leg.joint_velocity_rad_s[:, j]),
            "extensor_capacity_isometric_Nm": iso.extensor_Nm[:, j],
            "flexor_capacity_isometric_Nm": iso.flexor_Nm[:, j],
            "extensor_capacity_shortening_Nm": sh.extensor_Nm[:, j],
            "flexor_capacity_shortening_Nm": sh.flexor_Nm[:, j],
            "passive_moment_isometric_Nm": iso.passive_Nm[:, j],
            "passive_moment_shortening_Nm": sh.passive_Nm[:, j],
            "unweighting_moment_Nm": cap.unweighting_Nm[:, j],
            "pedal_force_moment_Nm": pedal_moment[:, j],
            "target_mean_Nm": mean[:, j], "target_sd_Nm": sd[:, j]}))
    return pd.concat(frames, ignore_index=True)


def _muscle_table(cap, deg) -> pd.DataFrame:
    from cyclecli.model.capacity import Route

    leg = cap.leg
    frames = []
    for i, name in enumerate(MUSCLE_NAMES):
        cols = {"muscle": name, "crank_angle_deg": deg, "mt_length_m": leg.mt_length_m[:, i],
                "mt_velocity_m_s": leg.mt_velocity_m_s[:, i], "moment_arm_hip_m": leg.moment_arm_m[:, i, 0],
                "moment_arm_knee_m": leg.moment_arm_m[:, i, 1], "moment_arm_ankle_m": leg.moment_arm_m[:, i, 2]}
        for route in Route:
            rc = cap.routes[route]
            for state, mf in (("full", rc.full), ("passive", rc.passive)):
                cols[f"fiber_length_norm_{route.value}_{state}"] = mf.fiber_length_norm[:, i]
                cols[f"tendon_force_{route.value}_{state}_N"] = mf.tendon_force_N[:, i]
                cols[f"active_fiber_force_{route.value}_{state}_N"] = mf.active_force_N[:, i]
                cols[f"passive_fiber_force_{route.value}_{state}_N"] = mf.passive_force_N[:, i]
            lift = cap.lifts[route]
            cols[f"activation_max_lift_{route.value}"] = lift.activation[:, i]
            cols[f"lift_strength_gain_{route.value}_N"] = lift.strength_gain_N[:, i]
            cols[f"lift_passive_gain_{route.value}_N"] = lift.passive_gain_N[:, i]
        frames.append(pd.DataFrame(cols))
    return pd.concat(frames, ignore_index=True)


def _write(out, joints, muscles, pedal, table, meta, cap, deg, mean, sd, pedal_moment, fit, cadence_rpm):
    from cyclecli.io.capacity import FIGURE_STEM, write_capacity_tables
    from cyclecli.model.capacity import JOINTS, Route
    from cyclecli.report.capacity import capacity_figure

    paths = write_capacity_tables(out, joints=joints, muscles=muscles, pedal=pedal, shortfalls=table, **meta)
    iso, sh = cap.routes[Route.ISOMETRIC], cap.routes[Route.SHORTENING]
    curves = {}
    for j, joint in enumerate(JOINTS):
        beyond = (mean[:, j] > sh.extensor_Nm[:, j]) | (mean[:, j] < sh.flexor_Nm[:, j])
        curves[joint] = {"extensor_shortening": sh.extensor_Nm[:, j], "flexor_shortening": sh.flexor_Nm[:, j],
                         "extensor_isometric": iso.extensor_Nm[:, j], "flexor_isometric": iso.flexor_Nm[:, j],
                         "passive": sh.passive_Nm[:, j], "target_mean": mean[:, j], "target_sd": sd[:, j],
                         "unweighting": cap.unweighting_Nm[:, j], "pedal_force": pedal_moment[:, j],
                         "shortfall": beyond}
    note = (f"Muscle set {meta['parameter_set']}; hip ({fit.hip_x_m:.3f}, {fit.hip_y_m:.3f}) m from the crank "
            f"centre, crank {fit.crank_length_m:.3f} m; {cadence_rpm:.0f} rpm.")
    lift = {f"{r.value}": cap.lifts[r].pedal_force_y_N for r in Route}
    fig_paths, _ = capacity_figure(deg, curves, out / FIGURE_STEM, note=note,
                                   pedal={"max_isometric": lift["isometric"], "max_shortening": lift["shortening"],
                                          "target_mean": pedal["target_pedal_force_y_mean_N"].to_numpy(),
                                          "target_sd": pedal["target_pedal_force_y_sd_N"].to_numpy()})
    return [*paths, *fig_paths]


def summary_lines(result: CapacityResult, /) -> list[str]:
    """Lines summarising a result (``cyclecli capacity`` shows them): the fit, cadence and each shortfall range of
    the route of :data:`WARNING_ROUTE`.
    """
    from cyclecli.model.capacity import JOINTS

    lines = []
    say = lines.append
    say(f"moment capacity at {result.cadence_rpm:.0f} rpm, bike fit hip ({result.bike_fit.hip_x_m:.3f}, "
        f"{result.bike_fit.hip_y_m:.3f}) m, crank {result.bike_fit.crank_length_m:.3f} m")
    t = result.shortfalls
    t = t[t["route"] == WARNING_ROUTE]
    if t.empty:
        say("the targets and the unweighting moments lie within the capacity everywhere")
        return lines
    for joint in JOINTS:
        for demand in DEMANDS:
            rows = t[(t["joint"] == joint) & (t["demand"] == demand)]
            for r in rows.itertuples():
                say(f"{joint:5s} {r.side:8s} {demand:11s} short at {_range_text(r.start_deg, r.end_deg):>7s} deg: "
                    f"up to {r.worst_Nm:5.1f} N m at {r.worst_at_deg:5.1f} deg")
    for r in t[t["joint"] == "pedal"].itertuples():
        say(f"pedal Fy: the subjects' mean is above the largest upward force at {_range_text(r.start_deg, r.end_deg)} "
            f"deg: by up to {r.worst_Nm:.0f} N at {r.worst_at_deg:.1f} deg (asked {r.demand_Nm:.0f} N, can "
            f"{r.capacity_Nm:.0f} N)")
    return lines
