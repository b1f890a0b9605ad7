"""Helpers shared by the CLI commands: consoles, logging options, progress bars, reporting where outputs went.

Logging (every command, and the ``cyclecli`` group itself, accepts these options)::

    -v / -vv          more log output on stderr (info / debug)
    -q / --quiet      errors only: no status lines, tables or progress on stderr
    --log-file PATH   append a time-stamped log (info level, debug with -vv) to PATH, whatever -q says

What a command shows on the console (status lines, "wrote PATH", the optimiser's per-temperature line) is also
written into the log file, so a batch job's log reads like its terminal would.
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import click
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

console = Console(stderr=True)
"""Rich console on stderr: status, tables and progress (stdout stays clean for piping)."""

LOGGER_NAME = "cyclecli"
MIRROR_LOGGER_NAME = "cyclecli.console"
"""Logger of the console's messages, written only into ``--log-file`` (it does not propagate to stderr)."""

_LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
_state = {"verbose": 0, "quiet": False, "log_file": None}


def configure_logging(*, verbose: int | None = None, quiet: bool | None = None, log_file=None,
                      reset: bool = False) -> None:
    """Set up the ``cyclecli`` loggers for a command; arguments left None keep their current setting.

    Parameters
    ----------
    verbose : int, optional
        0: warnings, 1: info, 2 or more: debug, on stderr.
    quiet : bool, optional
        Errors only on stderr and a silent console (status, tables, progress).
    log_file : path-like, optional
        Append a plain, time-stamped log here (info level; debug with ``verbose >= 2``).
    reset : bool
        Forget the settings of an earlier command in this process first (the group does this).
    """
    from rich.logging import RichHandler

    if reset:
        _state.update(verbose=0, quiet=False, log_file=None)
    if verbose is not None:
        _state["verbose"] = int(verbose)
    if quiet is not None:
        _state["quiet"] = bool(quiet)
    if log_file is not None:
        _state["log_file"] = Path(log_file)
    v, q = _state["verbose"], _state["quiet"]
    level = logging.ERROR if q else logging.WARNING if v == 0 else logging.INFO if v == 1 else logging.DEBUG
    console.quiet = q
    root = logging.getLogger(LOGGER_NAME)
    mirror = logging.getLogger(MIRROR_LOGGER_NAME)
    for lg in (root, mirror):
        for h in list(lg.handlers):
            lg.removeHandler(h)
            h.close()
    stderr = RichHandler(show_path=False, console=console if not q else Console(stderr=True))
    stderr.setLevel(level)
    root.addHandler(stderr)
    root.setLevel(min(level, logging.DEBUG if v >= 2 else logging.INFO))
    mirror.propagate = False
    mirror.setLevel(logging.INFO)
    if _state["log_file"] is not None:
        path = _state["log_file"]
        if path.is_dir():
            from cyclecli.errors import UserInputError

            raise UserInputError("is a folder; --log-file needs a file", path=path, key="--log-file")
        fh = _LogFile(path, mode="a", encoding="utf-8", delay=True)
        fh.setFormatter(logging.Formatter(_LOG_FORMAT))
        fh.setLevel(logging.DEBUG if v >= 2 else logging.INFO)
        root.addHandler(fh)
        mirror.addHandler(fh)


class _LogFile(logging.FileHandler):
    """The ``--log-file`` handler: the file (and its folder) is made at the first record, not when the command
    starts, so a command refused before it logs anything (its output folder held by another run,
    :mod:`cyclecli.claim`) leaves a shared log file untouched.
    """

    def _open(self):
        Path(self.baseFilename).parent.mkdir(parents=True, exist_ok=True)
        return super()._open()


# The options of a subcommand only add to the group's settings (reset at every invocation of the group), so
# their default values (no -v, no -q) change nothing: a pipeline stage invoking a command keeps the run's settings.
def _on_verbose(_ctx, _param, value):
    if value:
        configure_logging(verbose=value)
    return value


def _on_quiet(_ctx, _param, value):
    if value:
        configure_logging(quiet=True)
    return value


def _on_log_file(_ctx, _param, value):
    if value is not None:
        configure_logging(log_file=value)
    return value


def logging_options() -> list[click.Option]:
    """The ``-v``, ``-q`` and ``--log-file`` options (not passed to the command's function)."""
    return [
        click.Option(["-v", "--verbose"], count=True, expose_value=False, is_eager=True, callback=_on_verbose,
                     help="More log output (-v info, -vv debug)."),
        click.Option(["-q", "--quiet"], is_flag=True, default=False, expose_value=False, is_eager=True,
                     callback=_on_quiet,
                     help="Errors only: no status, tables or progress on stderr."),
        click.Option(["--log-file"], type=click.Path(dir_okay=False, path_type=Path), expose_value=False,
                     is_eager=True, callback=_on_log_file,
                     help="Append a time-stamped log (what the console shows, info messages) to this file."),
    ]


def add_logging_options(command: click.Command) -> click.Command:
    """Give ``command`` the logging options (idempotent); returns it."""
    have = {p.name for p in command.params}
    for opt in logging_options():
        if opt.name not in have:
            command.params.append(opt)
    return command


def say(message: str, /, *, markup: str | None = None) -> None:
    """Show a status line on the console (rich ``markup`` if given) and write ``message`` into the log file."""
    console.print(markup if markup is not None else message, markup=markup is not None, highlight=False,
                  soft_wrap=True)
    logging.getLogger(MIRROR_LOGGER_NAME).info("%s", message)


@contextlib.contextmanager
def progress_bar(description: str, total: int):
    """A rich progress bar; yields ``advance(n=1)``. Transient and quiet when not attached to a terminal."""
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=True,
                        disable=not console.is_terminal)
    with progress:
        task = progress.add_task(description, total=total)
        yield lambda n=1: progress.advance(task, n)


def final_path(path, /) -> Path:
    """Where ``path`` will be once the pipeline stage that writes it has finished.

    A stage of ``cyclecli run`` writes into ``<output>.partial/`` (with the runner's marker file) and renames that
    folder to ``<output>`` when it succeeds (:mod:`cyclecli.pipeline.runner`); a path inside it is reported under
    its final name, which is the one that exists afterwards.
    """
    from cyclecli.pipeline.runner import PARTIAL_MARKER

    p = Path(path)
    parts = list(p.parts)
    for i in range(len(parts) - 1, -1, -1):
        if parts[i].endswith(".partial") and (Path(*parts[:i + 1]) / PARTIAL_MARKER).exists():
            parts[i] = parts[i][: -len(".partial")]
    return Path(*parts) if parts else p


def say_wrote(*paths) -> None:
    """Report the output paths of a command (final names, see :func:`final_path`)."""
    for p in paths:
        f = final_path(p)
        say(f"wrote {f}", markup=f"[green]wrote[/green] {escape(str(f))}")
