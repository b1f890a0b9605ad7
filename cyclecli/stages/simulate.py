"""The ``simulate`` stage: excitations -> a forward-dynamic simulation of the bicycle-rider model and its files.

Files (docs/design.md section 4, :mod:`cyclecli.io.simulation`): ``state_history.parquet``,
``last_revolution.parquet``, ``muscle_work.csv``, ``revolutions.csv`` and ``energetics.json``.

By default the model rides its model file's bike fit and crank load. ``bike_fit_from`` / ``conditions_from``
(``--bike-fit-from``, ``--conditions-from``) take the hip position and crank length, and the cadence and brake
power, from a targets folder (what ``inverse-dynamics`` recorded, as ``cyclecli optimize`` takes them) or from an
optimize result folder (what the optimisation rode, ``result.json``): with both from a result folder, its
``excitations.toml`` is re-simulated exactly as it was optimised.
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
    bike_fit_from : str, optional
        Targets folder or optimize result folder whose bike fit the model rides (default: the model file's).
    conditions_from : str, optional
        Targets folder or optimize result folder whose cadence and brake power the model rides (default: the
        model file's ``[crank_load]``).
    """

    model: str | None = dataclasses.field(default=None, metadata={"path": True})
    revolutions: int = 4
    integrator: Integrator | None = None
    bike_fit_from: str | None = dataclasses.field(default=None, metadata={"path": True})
    conditions_from: str | None = dataclasses.field(default=None, metadata={"path": True})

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
    fit = {"hip_x_m": model.tables.bicycle.hip_x_m, "hip_y_m": model.tables.bicycle.hip_y_m,
           "crank_length_m": model.tables.bicycle.crank_length_m, "source": "model"}
    conditions = None
    if config.bike_fit_from is not None:
        values, where = ride_of(config.bike_fit_from, model, "bike_fit")
        try:
            model = model.with_bike_fit(**values)
        except UserInputError as exc:
            raise UserInputError(f"the model cannot ride the bike fit {values} of {where}: {exc.detail}",
                                 path=config.bike_fit_from, key="bike_fit_from") from None
        fit = {**values, "source": where}
    if config.conditions_from is not None:
        values, where = ride_of(config.conditions_from, model, "conditions")
        model = model.with_conditions(**values)
        conditions = {**values, "source": where}
    integrator = None if config.integrator is None else Integrator(config.integrator).value
    result = simulate(model, pattern, revolutions=int(config.revolutions), integrator=integrator)
    energetics = revolution_energetics(model, result) if result.ok else None
    paths: list = []
    if out_dir is not None:
        if excitations_path is None:
            excitations_path = write_excitations(pattern, Path(out_dir) / "excitations.toml",
                                                 header="excitations of a cyclecli.api.simulate call")
            paths.append(excitations_path)
        if conditions is not None:
            fit = {**fit, "conditions": conditions}
        paths += write_simulation(result, out_dir, pattern=pattern, model_path=model_path,
                                  excitations_path=excitations_path, energetics=energetics, bike_fit=fit)
    return SimulateResult(result=result, energetics=energetics, pattern=pattern, model=model, paths=tuple(paths),
                          out_dir=None if out_dir is None else Path(out_dir))


def ride_of(folder, model, what: str, /) -> tuple[dict, str]:
    """The bike fit (``what = "bike_fit"``) or the conditions (``"conditions"``) recorded in a folder, and a phrase
    naming where they came from.

    Parameters
    ----------
    folder : path-like
        An optimize result folder (``result.json``: what the optimisation rode) or a targets folder
        (``targets.parquet``: what ``cyclecli optimize`` would ride by default,
        :func:`cyclecli.model.bikefit.resolve_bike_fit`, :func:`cyclecli.model.conditions.resolve_conditions`).
    model : BicycleRiderModel
        Supplies the values a targets folder does not record (with a warning).

    Returns
    -------
    values : dict
        ``hip_x_m``, ``hip_y_m``, ``crank_length_m`` or ``cadence_rpm``, ``power_W``.
    where : str

    Raises
    ------
    UserInputError
        Neither kind of folder, or a result whose ``result.json`` lacks the record.
    """
    import json

    from cyclecli.model.bikefit import FIT_KEYS, resolve_bike_fit
    from cyclecli.model.conditions import resolve_conditions

    folder = Path(folder)
    key = f"{what}_from"
    keys = FIT_KEYS if what == "bike_fit" else ("cadence_rpm", "power_W")
    result_json = folder / "result.json"
    if result_json.is_file():
        try:
            rec = json.loads(result_json.read_text(encoding="utf-8")).get(what)
        except (OSError, ValueError, AttributeError) as exc:
            raise UserInputError(f"cannot read the optimize result ({exc})", path=result_json, key=key) from None
        if not isinstance(rec, dict) or not all(isinstance(rec.get(k), (int, float)) for k in keys):
            raise UserInputError(f"the result records no {what} ({', '.join(keys)}; written by an older cyclecli)",
                                 path=result_json, key=what)
        return {k: float(rec[k]) for k in keys}, f"optimize result {result_json}"
    if (folder / "targets.parquet").is_file():
        from cyclecli.io.targets import read_targets

        t = read_targets(folder)
        if what == "bike_fit":
            fit = resolve_bike_fit(model, targets_fit=t.bike_fit)
            return {k: getattr(fit, k) for k in keys}, f"targets {t.path}"
        cond = resolve_conditions(model, targets_conditions=t.conditions, targets_path=t.path)
        return cond.values(), f"targets {t.path}"
    raise UserInputError("expected an optimize result folder (result.json) or a targets folder (targets.parquet)",
                         path=folder, key=key)
