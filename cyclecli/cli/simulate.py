"""``cyclecli simulate``: run the forward-dynamic bicycle-rider model with block excitations."""

from __future__ import annotations

import click

from cyclecli.model.model import Integrator


@click.command("simulate")
@click.option("--excitations", "excitations_path", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="Excitation TOML file ([excitations.GROUP] onset_deg, offset_deg, magnitude).")
@click.option("--model", "model_path", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Model TOML file (default: the shipped Neptune & Hull 1998 model).")
@click.option("--revolutions", default=4, show_default=True, type=click.IntRange(1, 100),
              help="Crank revolutions to simulate; the last one is reported on the crank-angle grid.")
@click.option("--integrator", default=None, type=click.Choice([i.value for i in Integrator]),
              help="Integrator (default: the model file's, rk4 at 1 ms). radau: stiff reference, ~200x slower; "
                   "etdrk4, ros2: experimental, less accurate (docs/model.md).")
@click.option("--bike-fit-from", "bike_fit_from", default=None, type=click.Path(file_okay=False, path_type=str),
              help="Ride the bike fit (hip position, crank length) of a targets folder or of an optimize result "
                   "folder (default: the model file's).")
@click.option("--conditions-from", "conditions_from", default=None,
              type=click.Path(file_okay=False, path_type=str),
              help="Ride the cadence and brake power of a targets folder or of an optimize result folder "
                   "(default: the model file's [crank_load]).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=str),
              help="Output folder.")
def command(excitations_path, model_path, revolutions, integrator, bike_fit_from, conditions_from, out_dir):
    """Simulate the model for a number of revolutions; write the state history and the last revolution."""
    from cyclecli.cli._common import console, say, say_wrote
    from cyclecli.stages.simulate import SimulateConfig, run_simulate

    config = SimulateConfig(model=model_path, revolutions=revolutions,
                            integrator=None if integrator is None else Integrator(integrator),
                            bike_fit_from=bike_fit_from, conditions_from=conditions_from)
    with console.status(f"simulating {revolutions} revolutions (first run compiles the model, ~1 min)"):
        done = run_simulate(excitations_path, out_dir=out_dir, config=config)
    result = done.result
    for i, (c, p) in enumerate(zip(result.cadence_rpm_per_revolution, result.mean_power_W_per_revolution,
                                   strict=True), start=1):
        say(f"revolution {i}: cadence {c:6.1f} rpm, mean power {p:6.1f} W")
    colour = "green" if result.ok else "red"
    say(f"status {result.status} in {result.wall_time_s:.2f} s",
        markup=f"status [{colour}]{result.status}[/{colour}] in {result.wall_time_s:.2f} s")
    if done.energetics is not None:
        e = done.energetics
        plain = ("steady state" if e.steady_state else
                 f"NOT at steady state (|delta KE| > {100 * e.steady_state_tolerance:g} % of the work per revolution)")
        steady = "[green]steady state[/green]" if e.steady_state else f"[yellow]{plain}[/yellow]"
        line = (f"revolution {e.revolution}: crank power {e.crank_power_W:.1f} W, muscle power "
                f"{e.muscle_power_W:.1f} W (fibres {e.fiber_power_W:.1f} W), brake {e.brake_power_W:.1f} W, "
                f"delta KE {e.delta_kinetic_energy_J:+.2f} J = {100 * e.delta_kinetic_energy_fraction:+.2f} % "
                "of the work per revolution: ")
        say(line + plain, markup=line + steady)
    say_wrote(*done.paths)
    if not result.ok:
        raise click.exceptions.Exit(1)
