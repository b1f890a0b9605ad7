"""Run pipeline stages in order, skipping those whose inputs and parameters have not changed.

A stage is a :class:`Stage`: a key, the files or folders it reads, a JSON-serialisable record of everything else
that determines its output (its parameters), an output folder and a function that produces that folder. The
runner knows nothing about biomechanics; :mod:`cyclecli.pipeline.stages` builds the study's stages from a
pipeline file.

Up-to-date rule
---------------
Before a stage runs, the runner computes its *input hash*: SHA-256 of the stage key, its parameters, the cyclecli
version and the content (SHA-256) of every input file, listed by name. After a successful run it stores, in the
state file, the input hash and an *output hash* of every file in the output folder. A later run skips the stage
when the input hash is unchanged **and** the output folder still has exactly the recorded content; otherwise (or
with ``force``) it runs again. Because a stage's inputs are the outputs of the stage before it, a change
anywhere re-runs everything downstream whose input content actually changed, and nothing else.

Atomic stages
-------------
A stage writes into ``<output>.partial/``; only when it succeeds is that folder swapped into place, so an
interrupted or failed stage never leaves a half-written output folder behind. A stage that can resume (the
optimiser's checkpoint) is handed the partial folder of an interrupted run with the same input hash.

One writer per folder
---------------------
A run holds :func:`cyclecli.claim.claim_folder` on the pipeline's output folder (a second pipeline into it is
refused at once) and, while a stage runs, on that stage's folder (serially or on a Dask worker), so a command
writing into a stage folder meanwhile is refused, and a stage finding its folder claimed by another process
fails with that message.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from cyclecli import __version__
from cyclecli.claim import claim_folder
from cyclecli.errors import UserInputError
from cyclecli.io.atomic import file_sha256, write_text_atomic

logger = logging.getLogger(__name__)

STATE_FILE_NAME = "pipeline_state.json"
"""Name of the state file (in the pipeline's output folder) that holds the hashes of every stage."""

STATE_SCHEMA_VERSION = 1
PARTIAL_MARKER = ".cyclecli-partial.json"
"""Marker file inside ``<output>.partial/`` while a stage writes there (its input hash and key)."""


@dataclasses.dataclass(frozen=True)
class Stage:
    """One step of a pipeline.

    Parameters
    ----------
    key : str
        Unique name, e.g. ``"process"`` or ``"optimize.J7"``; the part before the first dot is the stage name
        used by ``--only``.
    inputs : tuple of Path
        Files or folders read by the stage; their content enters the input hash. Folders are hashed
        recursively (hidden files excluded).
    parameters : dict
        JSON-serialisable record of everything else that determines the output (options, criterion...).
    output_dir : Path
        Folder the stage produces.
    execute : callable
        ``execute(out_dir: Path, resume: bool) -> result`` writes the stage's outputs into ``out_dir`` (which
        exists) and returns the stage's result record (or None). ``resume`` is true when ``out_dir`` holds the
        partial output of an interrupted run with the same inputs.
    produced_by : dict
        Input path -> key of the stage that writes it, for the "run that stage first" message.
    """

    key: str
    inputs: tuple[Path, ...]
    parameters: dict
    output_dir: Path
    execute: Callable[[Path, bool], object]
    produced_by: dict = dataclasses.field(default_factory=dict)

    @property
    def name(self) -> str:
        """Stage name (the key up to the first dot)."""
        return self.key.split(".", 1)[0]


@dataclasses.dataclass(frozen=True)
class StageOutcome:
    """What happened to one stage: ``status`` is ``"ran"``, ``"skipped"`` or ``"not selected"``."""

    key: str
    status: str
    wall_time_s: float
    output_dir: Path
    reason: str = ""


def tree_hash(paths: Sequence[Path], /) -> tuple[str, dict]:
    """Content hash of files and folders.

    Parameters
    ----------
    paths : sequence of Path
        Files or folders. Folders contribute every non-hidden file below them, by relative path.

    Returns
    -------
    digest : str
        Hex SHA-256 over the sorted (name, file SHA-256) list.
    listing : dict
        Name -> file SHA-256 (names are ``<path>`` for files and ``<folder>/<relative path>`` for folder members).
    """
    listing = {}
    for p in paths:
        p = Path(p)
        if p.is_dir():
            for f in sorted(p.rglob("*")):
                rel = f.relative_to(p)
                if f.is_file() and not any(part.startswith(".") for part in rel.parts):
                    listing[f"{p.name}/{rel.as_posix()}"] = file_sha256(f)
        elif p.is_file():
            listing[p.name] = file_sha256(p)
    h = hashlib.sha256()
    for name in sorted(listing):
        h.update(name.encode())
        h.update(b"\0")
        h.update(listing[name].encode())
        h.update(b"\n")
    return h.hexdigest(), listing


def input_hash(stage: Stage, /) -> str:
    """Input hash of a stage: key, parameters, cyclecli version and input content (see module docstring)."""
    _, listing = tree_hash(stage.inputs)
    record = {"key": stage.key, "parameters": stage.parameters, "cyclecli_version": __version__,
              "inputs": listing}
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()


def load_state(path, /) -> dict:
    """Read the state file; a missing file is an empty state, a corrupt one is a user error."""
    path = Path(path)
    if not path.exists():
        return {"schema_version": STATE_SCHEMA_VERSION, "stages": {}}
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserInputError(f"corrupt pipeline state file ({exc}); delete it or run with --force",
                             path=path) from None
    if state.get("schema_version") != STATE_SCHEMA_VERSION or not isinstance(state.get("stages"), dict):
        raise UserInputError("pipeline state file of another version; delete it or run with --force", path=path)
    return state


def run_stages(stages: Sequence[Stage], /, *, state_path, force: bool = False, only: str | None = None,
               on_event: Callable[[str, Stage, int, int, str], None] | None = None,
               dry_run: bool = False, scheduler: str | None = None,
               local_workers: int | None = None) -> list[StageOutcome]:
    """Run ``stages`` in order, skipping up-to-date ones.

    Parameters
    ----------
    stages : sequence of Stage
        In execution order.
    state_path : path-like
        State file (JSON), rewritten atomically after every stage.
    force : bool
        Run the selected stages even if they are up to date.
    only : str, optional
        Run only the stages whose name (``"optimize"``) or key (``"optimize.J7"``) matches; their inputs must
        exist already.
    on_event : callable, optional
        ``on_event(event, stage, index, total, detail)`` with event ``"start"``, ``"skip"``, ``"result"`` (detail:
        the stage's result record, serial runs only), ``"done"`` or
        ``"would run"``; the CLI uses it to show progress. ``index`` counts from 1 over the selected stages.
    dry_run : bool
        Only say which stages would run (status ``"would run"``) and why; nothing is executed or written.
    scheduler : str, optional
        None: run the stages one after the other in this process. ``"tcp://HOST:PORT"``: submit every stage
        whose upstream stages are done as a task to that Dask cluster (independent stages run at once);
        ``"local"``: the same on a new ``LocalCluster`` of ``local_workers`` processes (default: one per core).
        Results, folders, state file and up-to-date checks are the same either way.
    local_workers : int, optional
        Workers of the ``"local"`` cluster.

    Returns
    -------
    list of StageOutcome

    Raises
    ------
    UserInputError
        If ``only`` matches no stage, or an input of a selected stage is missing.
    """
    state_path = Path(state_path)
    keys = [s.key for s in stages]
    if len(set(keys)) != len(keys):
        raise ValueError(f"duplicate stage keys in {keys}")
    selected = [s for s in stages if only is None or only in (s.name, s.key)]
    if not selected:
        names = sorted({s.name for s in stages} | set(keys))
        raise UserInputError(f"--only {only!r} matches no stage of this pipeline; stages: {', '.join(names)}")
    state = load_state(state_path)
    if dry_run:
        return _run_selected(selected, state, state_path, force, on_event, dry_run)
    with claim_folder(state_path.parent, purpose="pipeline output folder"):
        if scheduler is None:
            return _run_selected(selected, state, state_path, force, on_event, dry_run)
        with dask_client(scheduler, n_workers=local_workers) as client:
            return _run_selected_dask(selected, state, state_path, force, on_event, client)


def _run_selected(selected, state, state_path, force, on_event, dry_run):
    outcomes = []
    event = on_event or (lambda *a: None)
    pending = set()
    for i, stage in enumerate(selected, start=1):
        if dry_run and any(stage.produced_by.get(Path(p)) in pending for p in stage.inputs):
            reason = "an upstream stage would run first"
            event("would run", stage, i, len(selected), reason)
            outcomes.append(StageOutcome(stage.key, "would run", 0.0, stage.output_dir, reason))
            pending.add(stage.key)
            continue
        _check_inputs(stage)
        h_in = input_hash(stage)
        record = state["stages"].get(stage.key)
        up_to_date, reason = _up_to_date(stage, record, h_in)
        if dry_run:
            status = "skipped" if up_to_date and not force else "would run"
            reason = "--force" if force else reason
            if status == "would run":
                pending.add(stage.key)
            event("skip" if status == "skipped" else "would run", stage, i, len(selected), reason)
            outcomes.append(StageOutcome(stage.key, status, 0.0, stage.output_dir, reason))
            continue
        if up_to_date and not force:
            logger.info("%s: up to date, skipped", stage.key)
            event("skip", stage, i, len(selected), reason)
            outcomes.append(StageOutcome(stage.key, "skipped", 0.0, stage.output_dir, reason))
            continue
        reason = "--force" if force else reason
        event("start", stage, i, len(selected), reason)
        t0 = time.perf_counter()
        result = _execute_atomically(stage, h_in)
        wall = time.perf_counter() - t0
        _record(state, state_path, stage, h_in, wall)
        if result is not None:
            event("result", stage, i, len(selected), result)
        logger.info("%s: done in %.1f s", stage.key, wall)
        event("done", stage, i, len(selected), f"{wall:.1f} s")
        outcomes.append(StageOutcome(stage.key, "ran", wall, stage.output_dir, reason))
    return outcomes


def _check_inputs(stage: Stage) -> None:
    for p in stage.inputs:
        if not Path(p).exists():
            upstream = stage.produced_by.get(Path(p))
            hint = f": run stage '{upstream}' first" if upstream else ""
            raise UserInputError(f"missing input of stage '{stage.key}'{hint}", path=p)


def _up_to_date(stage: Stage, record, h_in: str) -> tuple[bool, str]:
    if record is None:
        return False, "never run"
    if record.get("input_hash") != h_in:
        return False, "inputs or parameters changed"
    if not stage.output_dir.is_dir():
        return False, "output missing"
    h_out, _ = tree_hash([stage.output_dir])
    if record.get("output_hash") != h_out:
        return False, "output changed since the last run"
    return True, "inputs, parameters and outputs unchanged"


def partial_dir(output_dir, /) -> Path:
    """The folder a stage writes into before it is renamed to ``output_dir``: ``<output_dir>.partial``."""
    out = Path(output_dir)
    return out.with_name(out.name + ".partial")


def _execute_atomically(stage: Stage, h_in: str):
    out = Path(stage.output_dir)
    # the stage folder is claimed from the look at its partial folder to the swap (here or on a Dask worker);
    # the stage function claims the partial folder it writes as well
    with claim_folder(out, purpose=f"pipeline stage {stage.key}"):
        return _swap_in(stage, h_in, out)


def _swap_in(stage: Stage, h_in: str, out: Path):
    partial = partial_dir(out)
    marker = partial / PARTIAL_MARKER
    resume = False
    if partial.is_dir():
        try:
            resume = json.loads(marker.read_text(encoding="utf-8")).get("input_hash") == h_in
        except (OSError, json.JSONDecodeError):
            resume = False
        if not resume:
            shutil.rmtree(partial)
    partial.mkdir(parents=True, exist_ok=True)
    write_text_atomic(marker, json.dumps({"input_hash": h_in, "key": stage.key}))
    if resume:
        logger.info("%s: resuming the interrupted run in %s", stage.key, partial)
    result = stage.execute(partial, resume)
    marker.unlink()
    old = out.with_name(f".{out.name}.old-{os.getpid()}")
    if out.exists():
        os.replace(out, old)
    os.replace(partial, out)
    if old.exists():
        shutil.rmtree(old)
    return result


# ----------------------------------------------------------------------------------------------------------
# Dask: independent stages as tasks of a cluster
# ----------------------------------------------------------------------------------------------------------

LOCAL_SCHEDULER = "local"
"""``scheduler`` value that starts a :class:`distributed.LocalCluster` on this machine."""


def _remote_execute(stage: Stage, h_in: str) -> float:
    """What a Dask task runs: the stage, into its partial folder, swapped in on success (as serially); returns
    its wall time on the worker (s), without the time it waited for a worker.

    A task re-run after its worker died finds the partial folder with the same input hash and resumes it (an
    optimisation continues from its checkpoint).
    """
    t0 = time.perf_counter()
    _execute_atomically(stage, h_in)
    return time.perf_counter() - t0


@contextlib.contextmanager
def dask_client(scheduler: str, /, *, n_workers: int | None = None):
    """A :class:`distributed.Client` of the cluster at ``scheduler`` (``tcp://HOST:8786``), or of a new
    ``LocalCluster`` (processes with one thread each) for ``"local"``; closed (and the local cluster shut down)
    on exit.

    Raises
    ------
    UserInputError
        If ``distributed`` is not installed (``pip install cyclecli[dask]``) or the scheduler cannot be reached.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UserInputError("--scheduler needs Dask distributed: pip install 'cyclecli[dask]'",
                             key="scheduler") from None
    cluster = None
    try:
        if scheduler == LOCAL_SCHEDULER:
            from cyclecli.optimize.parallel import default_workers

            # one numba thread per worker process: the workers, not numba's pool, share the cores; the dashboard
            # on a free port (None still means :8787, which warns when another cluster holds it)
            cluster = LocalCluster(n_workers=n_workers or default_workers(), threads_per_worker=1, processes=True,
                                   dashboard_address=":0", env={"NUMBA_NUM_THREADS": "1"})
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="30s")
            except (OSError, TimeoutError) as exc:
                raise UserInputError(f"cannot reach the Dask scheduler {scheduler!r} ({exc})",
                                     key="scheduler") from None
        try:
            yield client
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def _run_selected_dask(selected, state, state_path, force, on_event, client):
    """Run the selected stages on a Dask cluster: a stage is submitted as soon as every selected stage that
    produces one of its inputs has finished (or was skipped); up-to-date checks, state updates and events happen
    here, the stage's work on a worker.
    """
    from distributed import wait

    event = on_event or (lambda *a: None)
    index = {s.key: i for i, s in enumerate(selected, start=1)}
    keys = set(index)
    deps = {s.key: {s.produced_by[Path(p)] for p in s.inputs if s.produced_by.get(Path(p)) in keys} for s in selected}
    done: set = set()
    waiting = list(selected)
    running: dict = {}
    outcomes: dict = {}
    try:
        while waiting or running:
            for stage in [s for s in waiting if deps[s.key] <= done]:
                waiting.remove(stage)
                i = index[stage.key]
                _check_inputs(stage)
                h_in = input_hash(stage)
                up_to_date, reason = _up_to_date(stage, state["stages"].get(stage.key), h_in)
                if up_to_date and not force:
                    logger.info("%s: up to date, skipped", stage.key)
                    event("skip", stage, i, len(selected), reason)
                    outcomes[stage.key] = StageOutcome(stage.key, "skipped", 0.0, stage.output_dir, reason)
                    done.add(stage.key)
                    continue
                reason = "--force" if force else reason
                event("start", stage, i, len(selected), reason)
                fut = client.submit(_remote_execute, stage, h_in, key=f"cyclecli-{stage.key}-{h_in[:16]}",
                                    pure=False, retries=0)
                running[fut] = (stage, h_in, time.perf_counter(), reason)
            if not running:
                if waiting:  # pragma: no cover - a dependency cycle cannot be built by build_stages
                    raise RuntimeError(f"stages waiting for each other: {[s.key for s in waiting]}")
                break
            finished = wait(list(running), return_when="FIRST_COMPLETED").done
            for fut in finished:
                stage, h_in, _t0, reason = running.pop(fut)
                wall = float(fut.result())  # a failed stage raises here, as it would serially
                _record(state, state_path, stage, h_in, wall)
                logger.info("%s: done in %.1f s", stage.key, wall)
                event("done", stage, index[stage.key], len(selected), f"{wall:.1f} s")
                outcomes[stage.key] = StageOutcome(stage.key, "ran", wall, stage.output_dir, reason)
                done.add(stage.key)
    finally:
        for fut in running:
            fut.cancel()
    return [outcomes[s.key] for s in selected if s.key in outcomes]


def _record(state, state_path, stage, h_in, wall):
    h_out, _ = tree_hash([stage.output_dir])
    state["stages"][stage.key] = {
        "input_hash": h_in, "output_hash": h_out, "wall_time_s": round(wall, 3),
        "finished_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "cyclecli_version": __version__, "output_dir": str(stage.output_dir)}
    write_text_atomic(state_path, json.dumps(state, indent=2, sort_keys=True) + "\n")
