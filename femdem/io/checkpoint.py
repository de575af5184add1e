"""Checkpoints: a run's whole state in one file, written atomically, and a guard that turns
SIGTERM or Ctrl-C into a last checkpoint and a clean exit.

A checkpoint is a pickle of a dict of picklable objects (a ``Simulation`` is one: its arrays,
walls, servos, ledger, law and neighbour list with the contact and bond history; the
compiled stepping is rebuilt on first use). It is written to a temporary file beside the
target, flushed to disk and renamed over it, so a run killed while writing leaves the last
complete checkpoint in place.
"""

import os
import pickle
import signal

from ..errors import InputError
from .atomic import write_atomically

FORMAT = 5   # 2: Simulation has auto_dt; 3: balanced pair chunks, Particles.share; 4: law_state, events; 5: wall gap


def save(path, state):
    """Write ``state`` (a dict) to ``path`` atomically. Returns the file size, bytes."""
    from .. import __version__
    data = {"format": FORMAT, "femdem": __version__, "state": state}
    return write_atomically(path, lambda fh: pickle.dump(data, fh, protocol=5))


def load(path):
    """The state dict saved at ``path``; a missing, foreign or truncated file is refused by name."""
    if not os.path.exists(path):
        raise InputError(f"checkpoint: no file {path!r} to resume from; run without --resume first "
                         "(with --checkpoint-every) or give the right --out.")
    try:
        with open(path, "rb") as fh:
            data = pickle.load(fh)
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as e:
        raise InputError(f"checkpoint: {path!r} is not a readable femdem checkpoint ({e}).") from e
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"checkpoint: {path!r} has format {data.get('format') if isinstance(data, dict) else '?'}, "
                         f"this femdem reads format {FORMAT}; rerun from the start.")
    return data["state"]


class StopGuard:
    """``with StopGuard() as guard:`` — SIGTERM and SIGINT (Ctrl-C) set ``guard.stop`` instead of
    killing the process, so the run loop can write a last checkpoint at its next safe point
    and leave; a second signal of the same kind kills as usual. The handlers are restored on
    exit. In threads other than the main one (no signal handling there) it does nothing."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self):
        self.stop = None
        self._old = {}

    def _handle(self, signum, frame):
        if self.stop is not None:   # a second signal: the default action
            signal.signal(signum, self._old.get(signum, signal.SIG_DFL))
            os.kill(os.getpid(), signum)
            return
        self.stop = signal.Signals(signum).name

    def __enter__(self):
        try:
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        except ValueError:   # not the main thread
            self._old = {}
        return self

    def rearm(self):
        """Install the handlers again: a library initialised since (PETSc installs its own
        SIGTERM handler, which aborts) has replaced them at the C level."""
        for s in self._old:
            signal.signal(s, self._handle)

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


class Checkpoints:
    """A case's checkpoint policy: ``offer(state, steps)`` after each safe point saves ``state``
    to ``path`` when ``every`` steps (0: never) have passed since the last save, and — when
    SIGTERM or Ctrl-C came meanwhile (a StopGuard is held from construction to ``close``) —
    saves and exits with a message saying how to resume."""

    def __init__(self, path, every=0):
        if int(every) < 0:
            raise InputError(f"checkpoint: '--checkpoint-every' must be >= 0 steps (0: none), got {every}.")
        self.path, self.every = path, int(every)
        self.guard = StopGuard().__enter__()
        self.last = None
        self.saved = 0

    def offer(self, state, steps):
        if self.due(steps):
            self.write(state, steps)
        self.exit_if_stopped(steps)

    def due(self, steps):
        """True when a save is due at ``steps``: ``every`` steps since the last, or a signal came."""
        if self.last is None:
            self.last = steps
        return bool(self.guard.stop) or bool(self.every and steps - self.last >= self.every)

    def rearm(self):
        self.guard.rearm()

    def stopping(self):
        return self.guard.stop is not None

    def write(self, state, steps):
        """Save ``state`` now (None: this rank writes nothing, under MPI only rank 0 writes)."""
        if state is not None:
            save(self.path, state)
        self.last, self.saved = steps, self.saved + 1

    def exit_if_stopped(self, steps, stop=None):
        """After a signal (or ``stop``: a signal on another rank), release the guard and exit
        with a message saying how to resume."""
        stop = stop or self.guard.stop
        if stop:
            self.close()
            raise SystemExit(f"stopped by {stop} at step {steps}: checkpoint written to {self.path}; "
                             "run the same command with --resume to continue.")

    def close(self):
        self.guard.__exit__(None, None, None)
