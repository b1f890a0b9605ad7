"""SIGINT and SIGTERM honoured within seconds at any point of a command, even inside compiled code.

Python runs a signal handler only when the main thread executes bytecode. A long numba compilation (LLVM passes
are one C call each), a ``nogil`` compiled batch on the main thread or a wait on worker processes can keep it away
from bytecode for tens of seconds, which is why a Ctrl-C used to go unanswered for over a minute. The
:func:`guard` used by the CLI therefore works on two levels:

1. **Orderly path.** A Python handler turns the first SIGINT or SIGTERM into :class:`Interrupted` (a
   ``KeyboardInterrupt`` carrying the signal number) in the main thread; the code unwinds through its
   ``except``/``finally`` clauses (the optimiser leaves its last temperature's checkpoint on disk, the worker
   pool is killed) and the CLI exits with ``128 + signum`` (130 for SIGINT, 143 for SIGTERM) through
   :func:`exit_after_interrupt`, which skips the interpreter's slow finalisation once everything is flushed.
   Inside :func:`critical` (a checkpoint being written) the exception is held back until the block ends, so a
   checkpoint is never abandoned half-way; in a frame that would swallow it (a finaliser, llvmlite's ctypes
   callbacks during a numba compilation) the signal is delivered again :data:`REDELIVER_S` later. Any error
   after the signal is treated as part of the interruption (the CLI exits 130 / 143 without a traceback).
2. **Watchdog.** :func:`signal.set_wakeup_fd` makes the C-level handler write the signal number to a pipe at
   once, whatever the main thread is doing. A watchdog thread blocked on that pipe (no GIL held while it waits)
   gives the orderly path :data:`GRACE_S` seconds; if the process is still alive then, it runs the registered
   emergency cleanups (:func:`on_emergency`: kill worker processes), waits for any :func:`critical` block to
   finish, prints the registered message (:func:`set_exit_message`) and calls :func:`os._exit` with
   ``128 + signum``. The state on disk is then what the last finished checkpoint wrote (atomically).

The watchdog needs the GIL for those few lines; numba compilation releases it inside every LLVM call and the
model's batch kernel is ``nogil``, so it gets it. Only the main thread can install handlers: :func:`guard` is a
no-op elsewhere (and in-process test runners never receive a real signal, so they never reach ``os._exit``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import signal
import sys
import threading
import time

logger = logging.getLogger(__name__)

GRACE_S = 2.5
"""Seconds the orderly path gets after a signal before the watchdog exits the process (total budget: 5 s)."""

HANDLED = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread by SIGINT or SIGTERM while :func:`guard` is active."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        """``128 + signum``: 130 for SIGINT, 143 for SIGTERM (the shell convention)."""
        return 128 + self.signum


class _State:
    def __init__(self):
        self.lock = threading.Lock()
        self.active = False
        self.signum = None          # first signal received
        self.t_signal = None        # monotonic time of that signal (as seen by the watchdog or the handler)
        self.critical_depth = 0     # main-thread critical blocks open
        self.pending = None         # signal held back by a critical block
        self.raised = False         # Interrupted has been raised
        self.critical_lock = threading.RLock()
        self.emergency = {}         # id -> callable
        self.message = ""


_STATE = _State()


def received() -> int | None:
    """The signal number received while the guard is active (None if none)."""
    return _STATE.signum


def exit_code_for(signum: int) -> int:
    """``128 + signum``."""
    return 128 + int(signum)


def on_emergency(key, func=None) -> None:
    """Register ``func()`` (e.g. kill worker processes) to run before an emergency exit; ``func=None`` removes it."""
    with _STATE.lock:
        if func is None:
            _STATE.emergency.pop(key, None)
        else:
            _STATE.emergency[key] = func


def set_exit_message(text: str) -> None:
    """The line printed to stderr by an emergency exit (e.g. where the last checkpoint is)."""
    _STATE.message = str(text)


@contextlib.contextmanager
def critical():
    """A block the watchdog does not cut (checkpoint writes); a signal raised inside it is raised at its end."""
    main = threading.current_thread() is threading.main_thread()
    with _STATE.critical_lock:
        if main:
            _STATE.critical_depth += 1
        try:
            yield
        finally:
            if main:
                _STATE.critical_depth -= 1
    if main and _STATE.critical_depth == 0 and _STATE.pending is not None and not _STATE.raised:
        signum, _STATE.pending = _STATE.pending, None
        _STATE.raised = True
        raise Interrupted(signum)


# Frames where a raised exception is swallowed ("Exception ignored in ...") instead of unwinding the program:
# finalisers, and llvmlite's ctypes callbacks into Python (its object cache notifies numba of compiled code while
# numba compiles; a lost exception there also breaks numba's cache save).
_UNSAFE_PATH_PARTS = (f"{os.sep}llvmlite{os.sep}",)
_UNSAFE_FUNCTIONS = ("__del__",)
REDELIVER_S = 0.02
"""Delay before a signal that arrived in an unsafe frame is delivered again (it is raised at a safe point)."""


def _unsafe(frame) -> bool:
    if frame is None:
        return False
    code = frame.f_code
    return code.co_name in _UNSAFE_FUNCTIONS or any(p in code.co_filename for p in _UNSAFE_PATH_PARTS)


def _handler(signum, frame):
    if _STATE.raised:
        return  # a repeat while unwinding: the watchdog already guarantees the exit
    if _STATE.signum is None:
        _STATE.signum = signum
        if _STATE.t_signal is None:
            _STATE.t_signal = time.monotonic()
    if _STATE.critical_depth > 0:
        _STATE.pending = _STATE.signum
        return
    if _unsafe(frame):
        timer = threading.Timer(REDELIVER_S, signal.pthread_kill, (threading.main_thread().ident, signum))
        timer.daemon = True
        timer.start()
        return
    _STATE.raised = True
    raise Interrupted(_STATE.signum)


def _flush():
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()


def _emergency_exit(signum: int, grace_s: float) -> None:
    with _STATE.lock:
        cleanups = list(_STATE.emergency.values())
    for func in cleanups:
        try:
            func()
        except Exception:  # noqa: BLE001 - exiting anyway; report and go on with the next cleanup
            logger.exception("cleanup before exit failed")
    # a checkpoint being written finishes first (it is short); never wait more than a second for it
    _STATE.critical_lock.acquire(timeout=1.0)  # never released: the process ends below
    _flush()
    name = signal.Signals(signum).name
    text = (f"interrupted ({name}): the running computation did not stop within {grace_s:g} s (compiled code or "
            "compilation); exiting without it")
    if _STATE.message:
        text += f"; {_STATE.message}"
    with contextlib.suppress(OSError):
        os.write(2, (text + "\n").encode())
    os._exit(exit_code_for(signum))


def _watchdog(sig_r: int, stop_r: int, grace_s: float) -> None:
    while True:
        ready, _, _ = select.select([sig_r, stop_r], [], [])
        if stop_r in ready:
            return
        try:
            data = os.read(sig_r, 64)
        except BlockingIOError:
            continue
        nums = [b for b in data if b in HANDLED]
        if nums:
            break
    signum = _STATE.signum or nums[0]
    t0 = _STATE.t_signal or time.monotonic()
    _STATE.t_signal = t0
    remaining = t0 + grace_s - time.monotonic()
    ready, _, _ = select.select([stop_r], [], [], max(0.0, remaining))
    if ready:
        return
    _emergency_exit(_STATE.signum or signum, grace_s)


@contextlib.contextmanager
def guard(*, grace_s: float = GRACE_S):
    """Honour SIGINT and SIGTERM within the block (see the module docstring); a no-op outside the main thread.

    Parameters
    ----------
    grace_s : float
        Seconds between the signal and the watchdog's emergency exit.
    """
    if threading.current_thread() is not threading.main_thread() or _STATE.active:
        yield _STATE
        return
    sig_r, sig_w = os.pipe()
    stop_r, stop_w = os.pipe()
    os.set_blocking(sig_r, False)
    os.set_blocking(sig_w, False)
    old_handlers = {s: signal.getsignal(s) for s in HANDLED}
    old_fd = signal.set_wakeup_fd(sig_w, warn_on_full_buffer=False)
    _STATE.active, _STATE.signum, _STATE.t_signal, _STATE.pending, _STATE.raised = True, None, None, None, False
    _STATE.message = ""
    thread = threading.Thread(target=_watchdog, args=(sig_r, stop_r, grace_s), name="cyclecli-signal-watchdog",
                              daemon=True)
    thread.start()
    try:
        for s in HANDLED:
            signal.signal(s, _handler)
        yield _STATE
    finally:
        for s, h in old_handlers.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        signal.set_wakeup_fd(old_fd)
        os.write(stop_w, b"x")
        thread.join(timeout=1.0)
        for fd in (sig_r, sig_w, stop_r, stop_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        with _STATE.lock:
            _STATE.emergency.clear()
        _STATE.active, _STATE.signum, _STATE.pending, _STATE.raised = False, None, None, False


def exit_after_interrupt(code: int) -> None:
    """Leave the process with ``code`` after an interrupt (call it inside :func:`guard`).

    After a real signal, output is flushed and the process ends with :func:`os._exit` (the interpreter's
    finalisation, about 1-3 s with numba loaded on a busy machine, would eat the 5 s budget; everything that
    matters is on disk already). Without one (an in-process ``KeyboardInterrupt``, a test runner) it raises
    ``SystemExit(code)`` as usual.
    """
    if _STATE.signum is not None:
        _flush()
        logging.shutdown()
        os._exit(int(code))
    raise SystemExit(int(code))
