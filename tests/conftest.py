"""Shared test fixtures.

``reference_dir`` points at ``../shared/reference`` beside the project; tests that use it skip when it is
absent (the project must run without it). ``spawn`` starts subprocesses that are killed and reaped at teardown
whatever happens (use it for every long-lived subprocess; ``subprocess.run`` reaps its child itself).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def _reference_dir() -> Path:
    env = os.environ.get("CYCLECLI_REFERENCE_DIR")
    return Path(env) if env else PROJECT_ROOT.parent / "shared" / "reference"


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """``../shared/reference`` (or $CYCLECLI_REFERENCE_DIR); skips the test when it is absent."""
    d = _reference_dir()
    if not d.is_dir():
        pytest.skip(f"reference data not found at {d}")
    return d


@pytest.fixture(scope="session")
def sample_data_dir() -> Path:
    """The shipped ``sample_data/`` folder."""
    return PROJECT_ROOT / "sample_data"


class TrackedProcess:
    """A ``subprocess.Popen`` whose merged stdout/stderr lines a daemon thread collects (with arrival times)."""

    def __init__(self, args, **kwargs):
        import subprocess
        import threading
        import time

        self.popen = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                      start_new_session=True, **kwargs)
        self.lines: list[tuple[float, str]] = []
        self._clock = time.monotonic
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.popen.stdout:
            self.lines.append((self._clock(), line.rstrip("\n")))

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def output(self) -> str:
        return "\n".join(t for _, t in self.lines)

    def wait_until(self, condition, *, hang_guard_s: float = 1800.0, poll_s: float = 0.05) -> bool:
        """Poll ``condition()`` until it holds (True) or the process ended first (False).

        ``hang_guard_s`` only stops a hung test: it is no correctness condition (a cold numba compile on a loaded
        machine may take minutes).
        """
        import time

        end = time.monotonic() + hang_guard_s
        while time.monotonic() < end:
            if condition():
                return True
            if self.popen.poll() is not None:
                return bool(condition())
            time.sleep(poll_s)
        raise AssertionError(f"hang guard: nothing after {hang_guard_s} s\n{self.output}")

    def wait(self, *, hang_guard_s: float = 1800.0) -> int:
        """Wait for the exit (up to the hang guard) and for the output already written; the exit code."""
        self.popen.wait(timeout=hang_guard_s)
        # End of output comes when every writer closed the pipe: a surviving grandchild keeps it open, so do not
        # wait for it beyond reading what is buffered (milliseconds).
        self._reader.join(timeout=10)
        return self.popen.returncode

    def kill(self):
        """SIGKILL the process group (the process and any workers it started) and reap the process."""
        import os
        import signal

        # also when the process is gone: workers in its process group must not outlive the test
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self.popen.wait()
        self._reader.join(timeout=10)
        if not self._reader.is_alive():
            self.popen.stdout.close()


@pytest.fixture()
def spawn():
    """Start subprocesses that are killed (with their process group) and reaped at teardown, whatever happens.

    ``spawn(args, **popen_kwargs) -> TrackedProcess``; output is merged and collected line by line.
    """
    started: list[TrackedProcess] = []

    def start(args, **kwargs) -> TrackedProcess:
        proc = TrackedProcess(args, **kwargs)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.kill()
