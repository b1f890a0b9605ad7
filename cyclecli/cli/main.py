"""The ``cyclecli`` click group.

Each stage lives in its own module ``cyclecli.cli.<module>`` exposing a click command called ``command``;
modules are imported only when their command runs (or ``--help`` lists them), so ``cyclecli --help`` is fast.
User errors (:class:`cyclecli.errors.UserInputError`) become a one-line message and exit code 2; SIGINT and SIGTERM
exit 130 and 143 within seconds (:mod:`cyclecli.signals`).
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import signal
import sys
from pathlib import Path

import click

from cyclecli import __version__, signals
from cyclecli.errors import UserInputError

# command name -> (module, one-line help shown by `cyclecli --help`)
COMMANDS = {
    "sample-data": ("cyclecli.cli.sample_data", "Generate the synthetic six-rider sample data set."),
    "process": ("cyclecli.cli.process", "Filter, differentiate and cut raw trials into crank cycles."),
    "inverse-dynamics": ("cyclecli.cli.inverse_dynamics", "Joint moments and the tracking targets."),
    "simulate": ("cyclecli.cli.simulate", "Run the forward-dynamic bicycle-rider model."),
    "optimize": ("cyclecli.cli.optimize", "Find muscle excitations that track the targets (J1..J7)."),
    "capacity": ("cyclecli.cli.capacity", "Muscle moment capacity vs the targets' joint moments."),
    "report": ("cyclecli.cli.report", "Table 2 and Figures 3-5 from optimisation results."),
    "run": ("cyclecli.cli.run", "Run a whole pipeline from a TOML file."),
    "export-opensim": ("cyclecli.cli.export_opensim", "The model and a result as OpenSim .osim/.sto/.mot files."),
    "quickstart": ("cyclecli.cli.quickstart", "Copy the sample data and quickstart pipeline to a folder, run it."),
    "warmup": ("cyclecli.cli.warmup", "Compile the model into numba's cache ahead of the first run."),
}


def _available(name: str) -> bool:
    module = COMMANDS[name][0]
    return importlib.util.find_spec(module) is not None


class LazyGroup(click.Group):
    """A group whose subcommands are imported on first use."""

    def list_commands(self, ctx):
        """Names of the stages that are installed."""
        return [n for n in COMMANDS if _available(n)]

    def get_command(self, ctx, cmd_name):
        """Import and return the command ``cmd_name``."""
        if cmd_name not in COMMANDS or not _available(cmd_name):
            return None
        from cyclecli.cli._common import add_logging_options

        module = importlib.import_module(COMMANDS[cmd_name][0])
        return add_logging_options(module.command)

    def format_commands(self, ctx, formatter):
        """List commands with their short help without importing them."""
        rows = [(n, COMMANDS[n][1]) for n in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def invoke(self, ctx):
        """Run the command; user errors become a clean message and exit code 2.

        SIGINT and SIGTERM are honoured within seconds at any point (:func:`cyclecli.signals.guard`): exit code
        130 or 143, no traceback.
        """
        with signals.guard():
            try:
                return super().invoke(ctx)
            except UserInputError as exc:
                click.secho(f"error: {exc}", fg="red", err=True)
                ctx.exit(exc.exit_code)
            except KeyboardInterrupt:
                click.secho("interrupted", fg="yellow", err=True)
                signals.exit_after_interrupt(signals.exit_code_for(signals.received() or signal.SIGINT))
            except click.exceptions.Exit as exc:
                if signals.received() is not None:  # a command that handled the signal itself (optimize)
                    signals.exit_after_interrupt(exc.exit_code)
                raise
            except Exception:
                signum = signals.received()
                if signum is None:
                    raise
                # the signal's exception was swallowed somewhere (a __del__, a library) and this error followed:
                # it is part of the interruption, not a bug to report with a traceback
                logging.getLogger(__name__).debug("error after %s", signal.Signals(signum).name, exc_info=True)
                click.secho("interrupted", fg="yellow", err=True)
                signals.exit_after_interrupt(signals.exit_code_for(signum))


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="cyclecli")
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug).")
@click.option("-q", "--quiet", is_flag=True, default=False,
              help="Errors only: no status, tables or progress on stderr.")
@click.option("--log-file", type=click.Path(dir_okay=False, path_type=Path),
              help="Append a time-stamped log (what the console shows, info messages) to this file.")
@click.pass_context
def cli(ctx, verbose, quiet, log_file):
    """cyclecli: cycling biomechanics from raw trials to a muscle-driven simulation.

    Re-creates Neptune & Hull (1998), J Biomech Eng 120:334. Stages: sample-data -> process ->
    inverse-dynamics -> optimize (simulate) -> report; `run` executes a pipeline TOML. The logging options
    -v, -q and --log-file are accepted here and after every command. The documents named in the help texts
    (docs/*.md) are in the source tree, in the installed package (cyclecli/bundled/docs) and in every folder
    made by `cyclecli quickstart`.
    """
    from cyclecli.cli._common import configure_logging

    configure_logging(verbose=verbose, quiet=quiet, log_file=log_file, reset=True)
    ctx.ensure_object(dict)
    ctx.obj["verbose"] = verbose


def main():  # pragma: no cover - console entry convenience
    """Entry point for ``python -m cyclecli``."""
    cli(prog_name="cyclecli")
    sys.exit(0)
