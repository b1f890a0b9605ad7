"""The ``simulate`` stage: excitations -> a forward-dynamic simulation of the bicycle-rider model and its files.

Files (docs/design.md section 4, :mod:`cyclecli.io.simulation`): ``state_history.parquet``,
``last_revolution.parquet``, ``muscle_work.csv``, ``revolutions.csv`` and ``energetics.json``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from cyclecli.claim import claims_out_dir
from cyclecli.errors import UserInputError
from cyclecli.model.model import Integrator


@dataclasses.dataclass(frozen=True)
class SimulateConfig:
    """Settings of the stage (the options of ``cyclecli simulate``).

    Attributes
    ----------
    model : str, optional
        Model TOML file; default the shipped Neptune & Hull (1998) model.
    revolutions : int
        Crank revolutions to simulate (1 to 100); the last one is reported on the crank-angle grid.
    integrator : Integrator, optional
        Default: the model file's (rk4 at 1 ms).
    """

    model: str | None = dataclasses.field(default=None, metadata={"path": True})
    revolutions: int = 4
    integrator: Integrator | None = None

    def __post_init__(self):
        if isinstance(self.revolutions, bool) or not 1 <= int(self.revolutions) <= 100:
            raise UserInputError(f"expected 1 to 100 revolutions, found {self.revolutions}", key="revolutions")


@dataclasses.dataclass(frozen=True, eq=False)
class SimulateResult:
    """What :func:`run_simulate` computed and wrote.

    Attributes
    ----------
    result : cyclecli.model.simulate.SimulationResult
    energetics : cyclecli.model.energetics.RevolutionEnergetics or None
        Of the last revolution (None when the simulation failed or stalled).
    pattern : cyclecli.model.excitation.ExcitationPattern
    model : cyclecli.model.model.BicycleRiderModel
    paths : tuple of Path
        Files written (empty without ``out_dir``).
    out_dir : Path or None
    """

    result: object
    energetics: object
    pattern: object
    model: object
    paths: tuple
    out_dir: Path | None


@claims_out_dir
def run_simulate(inputs, /, *, out_dir=None, config: SimulateConfig | None = None, model=None) -> SimulateResult:
    """Simulate the model driven by the excitations ``inputs`` and write the outputs.

    Parameters
    ----------
    inputs : path-like or ExcitationPattern
        Excitation TOML file (``[excitations.GROUP] onset_deg, offset_deg, magnitude``) or the pattern itself.
    out_dir : path-like, optional
        Output folder; None: nothing is written. A pattern given without a file is written there as
        ``excitations.toml``.
    config : SimulateConfig, optional
        Default: ``SimulateConfig()``.
    model : BicycleRiderModel, optional
        An already loaded model, used instead of ``config.model``.

    Returns
    -------
    SimulateResult
    """
    from cyclecli.io.excitations import read_excitations, write_excitations
    from cyclecli.io.simulation import write_simulation
    from cyclecli.model.energetics import revolution_energetics
    from cyclecli.model.excitation import ExcitationPattern
    from cyclecli.model.model import DEFAULT_MODEL_FILE, load_model
    from cyclecli.model.simulate import simulate

    config = SimulateConfig() if config is None else config
    if isinstance(inputs, ExcitationPattern):
        pattern, excitations_path = inputs, None
    else:
        pattern, excitations_path = read_excitations(inputs), inputs
    if model is None:
        model = load_model(config.model)
        model_path = config.model or DEFAULT_MODEL_FILE
    else:
        model_path = model.source or DEFAULT_MODEL_FILE
    integrator = None if config.integrator is None else Integrator(config.integrator).value
    result = simulate(model, pattern, revolutions=int(config.revolutions), integrator=integrator)
    energetics = revolution_energetics(model, result) if result.ok else None
    paths: list = []
    if out_dir is not None:
        if excitations_path is None:
            excitations_path = write_excitations(pattern, Path(out_dir) / "excitations.toml",
                                                 header="excitations of a cyclecli.api.simulate call")
            paths.append(excitations_path)
        b = model.tables.bicycle
        fit = {"hip_x_m": b.hip_x_m, "hip_y_m": b.hip_y_m, "crank_length_m": b.crank_length_m, "source": "model"}
        paths += write_simulation(result, out_dir, pattern=pattern, model_path=model_path,
                                  excitations_path=excitations_path, energetics=energetics, bike_fit=fit)
    return SimulateResult(result=result, energetics=energetics, pattern=pattern, model=model, paths=tuple(paths),
                          out_dir=None if out_dir is None else Path(out_dir))
