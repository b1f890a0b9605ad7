"""The ``export-opensim`` stage: the model (and a simulate or optimize result) as OpenSim files.

The motion of a result is simulated again from its excitations (the simulation is deterministic; the export
refuses a result that the model does not reproduce). Files: ``bicycle_rider.osim`` and, with a result,
``states.sto``, ``controls.sto``, ``kinematics.mot``, ``muscle_forces.sto`` (:mod:`cyclecli.io.opensim`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

from cyclecli.claim import claims_out_dir
from cyclecli.errors import UserInputError
from cyclecli.model.model import Integrator

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class ExportOpenSimConfig:
    """Settings of the stage (the options of ``cyclecli export-opensim``).

    Attributes
    ----------
    model : str, optional
        Model TOML; default the result's model, else the shipped Neptune & Hull (1998) model.
    integrator : Integrator, optional
        Integrator the simulate result was made with; default the model file's.
    """

    model: str | None = dataclasses.field(default=None, metadata={"path": True})
    integrator: Integrator | None = None


@dataclasses.dataclass(frozen=True)
class ExportOpenSimResult:
    """What :func:`run_export_opensim` wrote: ``paths`` (tuple of Path)."""

    paths: tuple


CADENCE_TOLERANCE_RPM = 0.01
"""Largest difference of the re-simulated last-revolution cadence from the result's for it to be exported."""


def _result_inputs(result_dir: Path, model_path):
    """Excitations, revolutions, model file and a consistency check of a simulate or optimize result folder."""
    from cyclecli.io.excitations import excitations_from_mapping, read_excitations

    if (result_dir / "result.json").is_file() and (result_dir / "excitations.toml").is_file():
        record = json.loads((result_dir / "result.json").read_text(encoding="utf-8"))
        conf = record.get("configuration", {})
        model = model_path or conf.get("model") or None
        check = ("mean cadence of the last revolution", float(record["mean_cadence_rpm"]))
        return read_excitations(result_dir / "excitations.toml"), int(conf.get("revolutions", 4)), model, check
    if (result_dir / "state_history.parquet").is_file():
        from cyclecli.io.simulation import HISTORY_KIND
        from cyclecli.io.tables import read_table

        _, meta = read_table(result_dir / "state_history.parquet", kind=HISTORY_KIND)
        pattern = excitations_from_mapping({"excitations": {
            g: {"onset_deg": on, "offset_deg": off, "magnitude": mag}
            for g, on, off, mag in zip(_groups(), meta["excitations"]["onset_deg"], meta["excitations"]["offset_deg"],
                                       meta["excitations"]["magnitude"], strict=True)}}, source=result_dir)
        cad = meta["cadence_rpm_per_revolution"]
        return pattern, len(cad), model_path, ("mean cadence of the last revolution", float(cad[-1]))
    raise UserInputError("not a result folder of `cyclecli simulate` (state_history.parquet) or `cyclecli "
                         "optimize` (result.json, excitations.toml)", path=result_dir)


def _groups():
    from cyclecli.conventions import EXCITATION_GROUPS

    return EXCITATION_GROUPS


@claims_out_dir
def run_export_opensim(inputs=None, /, *, out_dir, config: ExportOpenSimConfig | None = None) -> ExportOpenSimResult:
    """Write the model and, for a result folder ``inputs`` of ``simulate`` or ``optimize``, its motion.

    Parameters
    ----------
    inputs : path-like, optional
        Result folder; None: the model only.
    out_dir : path-like
    config : ExportOpenSimConfig, optional

    Returns
    -------
    ExportOpenSimResult

    Raises
    ------
    UserInputError
        Not a result folder, or a result the model (and integrator) does not reproduce.
    """
    from cyclecli.io.atomic import write_text_atomic
    from cyclecli.io.opensim import leg_model_xml, result_storages, write_storage
    from cyclecli.model.model import load_model
    from cyclecli.model.simulate import simulate

    config = ExportOpenSimConfig() if config is None else config
    model_path = config.model
    integrator = None if config.integrator is None else Integrator(config.integrator).value
    result_dir = None if inputs is None else Path(inputs)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserInputError("exists and is not a folder", path=out_dir, key="--out")
    inputs = _result_inputs(result_dir, model_path) if result_dir is not None else None
    model = load_model(inputs[2] if inputs else model_path)
    tables, magnitudes = {}, None
    if inputs is not None:
        pattern, revolutions, _, (what, expected) = inputs
        result = simulate(model, pattern, revolutions=revolutions, integrator=integrator)
        got = float(result.cadence_rpm_per_revolution[-1]) if "last" in what else float("nan")
        # the optimiser's cadence is the batch simulator's mean over the last revolution (same model and steps,
        # another averaging): they agree to ~1e-4 rpm; a different model or integrator moves it by far more
        if not result.ok or not abs(got - expected) <= CADENCE_TOLERANCE_RPM:
            raise UserInputError(f"the model does not reproduce this result ({what}: {got:.6f} rpm here, "
                                 f"{expected:.6f} rpm in the result); give the --model / --integrator it was made "
                                 "with", path=result_dir)
        tables = result_storages(result, model)
        from cyclecli.conventions import EXCITATION_GROUPS, MUSCLE_GROUPS

        # the muscles' activation constants make OpenSim's activation law NH98 eq. 2 for this pattern
        magnitudes = [pattern.magnitude[EXCITATION_GROUPS.index(g)] for g in MUSCLE_GROUPS]
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [write_text_atomic(out_dir / "bicycle_rider.osim",
                                 leg_model_xml(model, excitation_magnitudes=magnitudes))]
    for name, (columns, header, in_degrees) in tables.items():
        written.append(write_storage(out_dir / name, columns, name=header, in_degrees=in_degrees))
    return ExportOpenSimResult(paths=tuple(written))
