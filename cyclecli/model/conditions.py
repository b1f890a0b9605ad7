"""The rider's conditions: the cadence the 4th revolution must keep and the power the brake absorbs.

NH98's subjects "pedaled at 90 rpm and 225 W" (Methods) on an electromagnetically braked ergometer, and the
optimisation constrained the cadence of the simulated 4th revolution to 90 +- 2 rpm. cyclecli takes both numbers
from the user's own data by default: ``inverse-dynamics`` records them in ``targets.parquet`` (metadata
``conditions``, :func:`cyclecli.stages.inverse_dynamics.measured_conditions`), so riders at 60 rpm and 150 W need
no configuration. Which number the targets give:

* the **protocol's** condition when every trial states it (``target_cadence_rpm``, ``target_power_W`` of the
  trials' ``[trial]`` table) and the trials agree: it is what the riders were asked to ride and what a
  constant-power ergometer imposed, and what NH98 report as their condition;
* otherwise the **measured mean** over the subjects (each subject's mean over their accepted cycles): the mean
  cadence, and the crank power of both legs estimated as twice the measured one-leg power (one instrumented
  pedal; the model's legs are symmetric, so it shares the brake power between them equally).

The sample data state 90 rpm and 225 W in their trial files; their measured means are 89.8 rpm and 227.1 W
(2 x 113.6 W), so they still ride 90 rpm and 225 W. :func:`resolve_conditions` takes the targets' values
(``source = "targets"``) or the model file's (``source = "model"``: ``[crank_load] reference_cadence_rpm`` and
``target_power_W``), explicit values overriding either, and names where each came from in every error.
:meth:`cyclecli.model.model.BicycleRiderModel.with_conditions` puts them into a model.
"""

from __future__ import annotations

import dataclasses
import enum
import logging

from cyclecli.errors import UserInputError

logger = logging.getLogger(__name__)

CADENCE_RANGE_RPM = (30.0, 160.0)
"""Cadences a run may target (the model's crank load saturates at ``min_cadence_rpm``, 20 rpm by default)."""
POWER_RANGE_W = (10.0, 1000.0)
"""Brake powers a run may ride (both legs): submaximal steady-state cycling."""


class ConditionsSource(enum.StrEnum):
    """Where the cadence and brake power of a run come from."""

    TARGETS = "targets"
    """What ``inverse-dynamics`` recorded in the targets' metadata (``conditions``)."""
    MODEL = "model"
    """The model file's ``[crank_load]`` table."""


@dataclasses.dataclass(frozen=True)
class RideConditions:
    """Cadence (rpm) and brake power of both legs (W) of a run, and where each came from.

    Attributes
    ----------
    cadence_rpm, power_W : float
    sources : dict
        ``cadence_rpm`` / ``power_W`` -> a phrase naming the file and key it came from.
    """

    cadence_rpm: float
    power_W: float
    sources: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready record (values and their sources)."""
        return {"cadence_rpm": float(self.cadence_rpm), "power_W": float(self.power_W),
                "sources": dict(self.sources)}

    def values(self) -> dict:
        """``{"cadence_rpm": ..., "power_W": ...}`` (the arguments of ``with_conditions``)."""
        return {"cadence_rpm": float(self.cadence_rpm), "power_W": float(self.power_W)}


def model_conditions(model, /) -> RideConditions:
    """The conditions of a model's ``[crank_load]`` table (reference cadence and brake power)."""
    c = model.tables.crank_load
    where = f"model file {model.source}" if model.source is not None else "the model"
    return RideConditions(c.reference_cadence_rpm, c.target_power_W,
                          {"cadence_rpm": f"{where} ([crank_load] reference_cadence_rpm)",
                           "power_W": f"{where} ([crank_load] target_power_W)"})


def resolve_conditions(model, /, *, source=ConditionsSource.TARGETS, targets_conditions: dict | None = None,
                       targets_path=None, cadence_rpm: float | None = None, power_W: float | None = None,
                       config_path=None) -> RideConditions:
    """The cadence and brake power a run uses: ``source`` for both, explicit values overriding it.

    Parameters
    ----------
    model : BicycleRiderModel
        Supplies the ``model`` values (and the fallback when the targets record none).
    source : ConditionsSource
    targets_conditions : dict, optional
        The targets' ``conditions`` metadata (``cadence_rpm``, ``power_W``, ``cadence_source``,
        ``power_source``); when ``source`` is ``targets`` and a value is missing (targets written by an older
        cyclecli, or by hand) the model file's is used and a warning is logged.
    targets_path, config_path : path-like, optional
        Named in the sources and in errors.
    cadence_rpm, power_W : float, optional
        Explicit values (``[conditions]`` of the optimize configuration, or options of a command).

    Raises
    ------
    UserInputError
        A value outside :data:`CADENCE_RANGE_RPM` / :data:`POWER_RANGE_W`, naming the value and where it came
        from.
    """
    source = ConditionsSource(source)
    base = model_conditions(model)
    values = base.values()
    sources = dict(base.sources)
    if source is ConditionsSource.TARGETS:
        tc = targets_conditions or {}
        missing = []
        for key in ("cadence_rpm", "power_W"):
            v = tc.get(key)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                values[key] = float(v)
                how = tc.get(key.split("_")[0] + "_source", "recorded")
                sources[key] = f"targets file {targets_path} (conditions.{key}, {how})"
            else:
                missing.append(key)
                sources[key] += " (the targets record none)"
        if missing:
            logger.warning("the targets %s record no %s (re-run inverse-dynamics to record them): using the model "
                           "file's", targets_path, " or ".join(missing))
    for key, v in (("cadence_rpm", cadence_rpm), ("power_W", power_W)):
        if v is not None:
            values[key] = float(v)
            sources[key] = f"config file {config_path} ([conditions] {key})" if config_path else f"{key} given"
    for key, (lo, hi), unit in (("cadence_rpm", CADENCE_RANGE_RPM, "rpm"), ("power_W", POWER_RANGE_W, "W")):
        if not lo <= values[key] <= hi:
            raise UserInputError(f"{key} = {values[key]:g} {unit} from {sources[key]}: expected {lo:g} to {hi:g} "
                                 f"{unit}", path=config_path if "config" in sources[key] else
                                 (targets_path if "targets" in sources[key] else model.source),
                                 key=key)
    return RideConditions(values["cadence_rpm"], values["power_W"], sources)
