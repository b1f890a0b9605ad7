"""``cyclecli export-opensim``: the model (and a simulate or optimize result) as OpenSim files."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import click

from cyclecli.cli._common import say_wrote
from cyclecli.errors import UserInputError

logger = logging.getLogger(__name__)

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


@click.command("export-opensim")
@click.argument("result_dir", required=False, type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (bicycle_rider.osim; with RESULT_DIR also states.sto, controls.sto, "
                   "kinematics.mot, muscle_forces.sto).")
@click.option("--model", "model_path", default=None, type=click.Path(dir_okay=False, exists=True, path_type=str),
              help="Model TOML [default: the result's model, else the shipped Neptune & Hull 1998 model].")
@click.option("--integrator", default=None, type=click.Choice(["rk4", "etdrk4", "ros2", "radau"]),
              help="Integrator the simulate result was made with [default: the model file's].")
def command(result_dir, out_dir, model_path, integrator):
    """Write the model and, for a RESULT_DIR of `simulate` or `optimize`, its motion as OpenSim files.

    The motion is simulated again from the result's excitations (the simulation is deterministic; the export
    refuses a result that the model does not reproduce). The model file holds the bicycle and rider: segments,
    the Delp knee, the 30 actuators on their gait2392 paths as Schutte muscles, the crank with the feet held on
    the pedal spindles, the crank load (docs/model.md, OpenSim export).
    """
    from cyclecli.io.atomic import write_text_atomic
    from cyclecli.io.opensim import leg_model_xml, result_storages, write_storage
    from cyclecli.model.model import load_model
    from cyclecli.model.simulate import simulate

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
    say_wrote(*written)
