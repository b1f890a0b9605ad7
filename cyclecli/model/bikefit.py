"""Where the model sits on the bicycle: hip position relative to the crank centre and crank length.

NH98 fixed the model's hip joint centre ("the hip joint center fixed") and had the subjects ride "a conventional
road racing bicycle adjusted to match their own bicycle's geometry"; the paper gives no seat position or crank
length. cyclecli therefore takes both from the subjects' own data by default: ``inverse-dynamics`` records the
mean hip joint centre relative to the crank spindle and the crank length in ``targets.parquet`` (metadata
``bike_fit``), and ``cyclecli optimize`` rides the model there (``[bike_fit] source``; see docs/model.md).

:func:`loop_check` verifies that the closed loop of the model's leg can be assembled at a fit over the whole
crank cycle with the subjects' mean pedal angle, and reports the joint ranges it implies.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math

import numpy as np

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class BikeFit:
    """Hip joint centre relative to the crank centre (global frame, x forward, y up) and crank length (m).

    Attributes
    ----------
    hip_x_m, hip_y_m, crank_length_m : float
    sources : dict
        Key -> where the value came from (``"targets"``, ``"model"``, ``"config"``).
    """

    hip_x_m: float
    hip_y_m: float
    crank_length_m: float
    sources: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def of_model(cls, model, /) -> BikeFit:
        """The fit of a model's ``[bicycle]`` table."""
        b = model.tables.bicycle
        return cls(b.hip_x_m, b.hip_y_m, b.crank_length_m,
                   {"hip_x_m": "model", "hip_y_m": "model", "crank_length_m": "model"})

    def to_dict(self) -> dict:
        """JSON-ready record (values and their sources)."""
        return {"hip_x_m": float(self.hip_x_m), "hip_y_m": float(self.hip_y_m),
                "crank_length_m": float(self.crank_length_m), "sources": dict(self.sources)}


@dataclasses.dataclass(frozen=True)
class LoopCheck:
    """Joint ranges of the model's right leg over a crank cycle at a bike fit.

    Attributes
    ----------
    closes : bool
        The loop closes (residual below 1e-9 m) at every sample.
    max_residual_m : float
    hip_flexion_deg, knee_flexion_deg, ankle_dorsiflexion_deg : tuple of float
        (min, max) over the cycle.
    within_joint_stops : bool
        Knee flexion above the knee-extension stop and the ankle between its stops
        (:class:`cyclecli.model.model.JointLimitsTable`) everywhere: the passive stops do not act.
    """

    closes: bool
    max_residual_m: float
    hip_flexion_deg: tuple
    knee_flexion_deg: tuple
    ankle_dorsiflexion_deg: tuple
    within_joint_stops: bool

    def to_dict(self) -> dict:
        """JSON-ready record."""
        return {"closes": bool(self.closes), "max_residual_m": float(self.max_residual_m),
                "hip_flexion_deg": [float(v) for v in self.hip_flexion_deg],
                "knee_flexion_deg": [float(v) for v in self.knee_flexion_deg],
                "ankle_dorsiflexion_deg": [float(v) for v in self.ankle_dorsiflexion_deg],
                "within_joint_stops": bool(self.within_joint_stops)}


def loop_check(model, crank_angle_deg, pedal_angle_deg, /) -> LoopCheck:
    """Assemble the right leg's loop at each crank angle with the given pedal angle; joint ranges.

    Parameters
    ----------
    model : BicycleRiderModel
        Already at the fit to check (:meth:`~cyclecli.model.model.BicycleRiderModel.with_bike_fit`).
    crank_angle_deg, pedal_angle_deg : array_like, shape (n,)
        A crank cycle and the pedal angle along it (e.g. the targets' grid and mean pedal angle).

    Returns
    -------
    LoopCheck
    """
    from cyclecli.model import kinematics as K

    th = np.radians(np.asarray(crank_angle_deg, dtype=float))
    ph = np.radians(np.asarray(pedal_angle_deg, dtype=float))
    args = (model.geo, model.knee.tx_table, model.knee.ty_table)
    z = np.zeros(3)
    zs = np.full((th.size, 3), np.nan)
    worst = 0.0
    for i, (a, p) in enumerate(zip(th, ph, strict=True)):
        res = math.inf
        if i > 0:  # warm start from the previous sample
            res = float(K.solve_loop(a, p, *args, z))
        if not res < 1e-9:  # first sample or lost branch: the two-link solution
            z[:] = 0.0
            z[0], z[1] = K.initial_guess(a, p, *args)
            res = float(K.solve_loop(a, p, *args, z))
        worst = max(worst, res) if math.isfinite(res) else math.inf
        zs[i] = z
    deg = np.degrees(zs)
    jl = model.tables.joint_limits
    within = bool(np.all(deg[:, 1] >= jl.knee_extension_limit_deg)
                  and np.all(deg[:, 2] >= jl.ankle_plantarflexion_limit_deg)
                  and np.all(deg[:, 2] <= jl.ankle_dorsiflexion_limit_deg))

    def rng(c):
        return (float(np.nanmin(deg[:, c])), float(np.nanmax(deg[:, c])))

    return LoopCheck(closes=bool(worst < 1e-9), max_residual_m=worst, hip_flexion_deg=rng(0),
                     knee_flexion_deg=rng(1), ankle_dorsiflexion_deg=rng(2), within_joint_stops=within)


class BikeFitSource(enum.StrEnum):
    """Where the hip position and crank length of a simulation come from."""

    TARGETS = "targets"
    """The subjects' mean, recorded by ``inverse-dynamics`` in the targets' metadata (``bike_fit``)."""
    MODEL = "model"
    """The model file's ``[bicycle]`` table."""


FIT_KEYS = ("hip_x_m", "hip_y_m", "crank_length_m")


def resolve_bike_fit(model, /, *, source=BikeFitSource.TARGETS, targets_fit: dict | None = None,
                     hip_x_m: float | None = None, hip_y_m: float | None = None,
                     crank_length_m: float | None = None) -> BikeFit:
    """The fit a run uses: ``source`` for every key, explicit values overriding it.

    Parameters
    ----------
    model : BicycleRiderModel
        Supplies the ``model`` values (and the fallback).
    source : BikeFitSource
    targets_fit : dict, optional
        The targets' ``bike_fit`` metadata; when ``source`` is ``targets`` but it is missing (targets written by
        an older cyclecli, or by hand), the model's values are used and a warning is logged.
    hip_x_m, hip_y_m, crank_length_m : float, optional
        Explicit values (source ``config``).
    """
    source = BikeFitSource(source)
    base = BikeFit.of_model(model)
    values = {k: getattr(base, k) for k in FIT_KEYS}
    sources = dict(base.sources)
    if source is BikeFitSource.TARGETS:
        if targets_fit and all(isinstance(targets_fit.get(k), (int, float)) for k in FIT_KEYS):
            values.update({k: float(targets_fit[k]) for k in FIT_KEYS})
            sources = {k: "targets" for k in FIT_KEYS}
        else:
            logger.warning("the targets record no bike fit (re-run inverse-dynamics to record it): the model "
                           "rides the model file's hip position and crank length")
            sources = {k: "model (targets have no bike_fit)" for k in FIT_KEYS}
    for k, v in (("hip_x_m", hip_x_m), ("hip_y_m", hip_y_m), ("crank_length_m", crank_length_m)):
        if v is not None:
            values[k] = float(v)
            sources[k] = "config"
    return BikeFit(**values, sources=sources)
