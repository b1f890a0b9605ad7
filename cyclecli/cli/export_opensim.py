"""``cyclecli export-opensim``: the model (and a simulate or optimize result) as OpenSim files."""

from __future__ import annotations

from pathlib import Path

import click

from cyclecli.cli._common import say_wrote
from cyclecli.model.model import Integrator


@click.command("export-opensim")
@click.argument("result_dir", required=False, type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (bicycle_rider.osim; with RESULT_DIR also states.sto, controls.sto, "
                   "kinematics.mot, muscle_forces.sto).")
@click.option("--model", "model_path", default=None, type=click.Path(dir_okay=False, exists=True, path_type=str),
              help="Model TOML [default: the result's model, else the shipped Neptune & Hull 1998 model].")
@click.option("--integrator", default=None, type=click.Choice([i.value for i in Integrator]),
              help="Integrator the simulate result was made with [default: the model file's].")
def command(result_dir, out_dir, model_path, integrator):
    """Write the model and, for a RESULT_DIR of `simulate` or `optimize`, its motion as OpenSim files.

    The motion is simulated again from the result's excitations (the simulation is deterministic; the export
    refuses a result that the model does not reproduce). The model file holds the bicycle and rider: segments,
    the Delp knee, the 30 actuators on their gait2392 paths as Schutte muscles, the crank with the feet held on
    the pedal spindles, the crank load (docs/model.md, OpenSim export).
    """
    from cyclecli.stages.export_opensim import ExportOpenSimConfig, run_export_opensim

    config = ExportOpenSimConfig(model=model_path, integrator=None if integrator is None else Integrator(integrator))
    say_wrote(*run_export_opensim(result_dir, out_dir=out_dir, config=config).paths)
