"""Checkpoints: a run's whole state in one file, written atomically, and a guard that turns
SIGTERM or Ctrl-C into a last checkpoint and a clean exit.

A checkpoint is a pickle of a dict of picklable objects. Each component saves itself as a
versioned record (``femdem.io.records``): a ``Simulation`` as its particles, neighbour list
with the contact and bond history, walls, fixes (servos, loads), ledger, law state and clock
(the compiled stepping is rebuilt on first use); a continuum, a coupling and a pile run each
as one.
It is written to a temporary file beside the target, flushed to disk and renamed over it,
so a run killed while writing leaves the last complete checkpoint in place.

A run spread over MPI ranks saves a set: each rank its own part (``<path>.<token>.rank<r>of<k>``),
then rank 0 the main file naming the set's token; the older parts go only after that, so a
run killed at any point leaves one complete set that the main file names.
"""

import glob
import os
import pickle
import signal
import uuid

from ..errors import InputError
from .atomic import write_atomically

# the envelope's format (format, femdem, state, command); what the state holds is versioned
# per component (femdem.io.records). Formats 1 to 4 held Simulations of older layouts.
FORMAT = 5


def save(path, state, command=None):
    """Write ``state`` (a dict) to ``path`` atomically, with the ``command`` that made it (a
    case's options, for ``load`` to compare). Returns the file size, bytes."""
    from .. import __version__

    data = {"format": FORMAT, "femdem": __version__, "state": state, "command": command}
    return write_atomically(path, lambda fh: pickle.dump(data, fh, protocol=5))


def load(path, command=None, defaults=None):
    """The state dict saved at ``path``; a missing, foreign or truncated file is refused by name,
    and so is one made by another command than ``command`` (a case's options; None: not
    compared, nor for a file saved without one). An option the saved command lacks (one added
    to the case since) counts as its value in ``defaults`` ({dest: default})."""
    if not os.path.exists(path):
        raise InputError(
            f"checkpoint: no file {path!r} to resume from; run without --resume first "
            "(with --checkpoint-every) or give the right --out."
        )
    try:
        with open(path, "rb") as fh:
            data = pickle.load(fh)
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as e:
        raise InputError(f"checkpoint: {path!r} is not a readable femdem checkpoint ({e}).") from e
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(
            f"checkpoint: {path!r} has format "
            f"{data.get('format') if isinstance(data, dict) else '?'}, "
            f"this femdem reads format {FORMAT}; rerun from the start."
        )
    saved = data.get("command")
    defaults = defaults or {}
    differ = (
        []
        if command is None or saved is None
        else sorted(
            k for k in set(saved) | set(command) if saved.get(k, defaults.get(k)) != command.get(k)
        )
    )
    if differ:
        raise InputError(
            f"checkpoint: {path!r} was made with other options: "
            + ", ".join(
                f"--{k.replace('_', '-')} {saved.get(k, defaults.get(k))!r} there, "
                f"{command.get(k)!r} here"
                for k in differ
            )
            + "; resume with the same options as the run that made it."
        )
    return data["state"]


def part_file(path, token, rank, ranks):
    """The file of rank ``rank``'s part (of ``ranks``) of the checkpoint set ``token`` at
    ``path``."""
    return f"{path}.{token}.rank{rank}of{ranks}"


def _together(comm, error, what):
    """Raise on every rank when any rank's ``error`` is set (one rank stopping alone would
    leave the others waiting)."""
    errors = [e for e in comm.allgather(error) if e]
    if errors:
        raise InputError(f"checkpoint: {what}: {errors[0]}.")


def save_parts(comm, path, main, part, command=None):
    """Save a set (collective): every rank's ``part`` to its own file, then ``main`` (rank 0's
    dict; the others pass None) to ``path`` with the set's token under "parts", then remove
    this rank's parts of older sets. Returns the bytes this rank wrote."""
    token = comm.bcast(uuid.uuid4().hex[:12] if comm.rank == 0 else None, root=0)
    mine = part_file(path, token, comm.rank, comm.size)
    nbytes, error = 0, None
    try:
        nbytes = save(mine, {"part": part, "token": token, "rank": comm.rank, "ranks": comm.size})
    except Exception as e:
        error = f"rank {comm.rank} could not write {mine!r} ({e})"
    _together(comm, error, "the parts were not all written, the last complete set is kept")
    error = None
    if comm.rank == 0:
        try:
            nbytes += save(path, {**main, "parts": {"token": token, "ranks": comm.size}}, command)
        except Exception as e:
            error = f"rank 0 could not write {path!r} ({e})"
    _together(comm, error, "the main file was not written, the last complete set is kept")
    for old in glob.glob(glob.escape(path) + f".*.rank{comm.rank}of*"):
        if old != mine:
            os.remove(old)
    return nbytes


def load_part(comm, path, main):
    """This rank's part of the set that ``main`` (the dict saved at ``path``, read on every
    rank) names; a set saved on another number of ranks, or a missing part, is refused on
    every rank by name. Collective."""
    ranks, token = main["parts"]["ranks"], main["parts"]["token"]
    if ranks != comm.size:
        raise InputError(
            f"checkpoint: {path!r} was saved by a run spread over {ranks} ranks, this one has "
            f"{comm.size}; resume with mpirun -n {ranks}."
        )
    mine = part_file(path, token, comm.rank, comm.size)
    part, error = None, None
    try:
        data = load(mine)
        if data.get("token") != token or data.get("rank") != comm.rank:
            error = f"{mine!r} is not rank {comm.rank}'s part of the set {path!r} names"
        part = data["part"]
    except InputError as e:
        error = str(e)
    _together(comm, error, f"cannot resume from {path!r}")
    return part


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
        if self.stop is not None:  # a second signal: the default action
            signal.signal(signum, self._old.get(signum, signal.SIG_DFL))
            os.kill(os.getpid(), signum)
            return
        self.stop = signal.Signals(signum).name

    def __enter__(self):
        try:
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        except ValueError:  # not the main thread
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

    def __init__(self, path, every=0, command=None):
        if int(every) < 0:
            raise InputError(
                f"checkpoint: '--checkpoint-every' must be >= 0 steps (0: none), got {every}."
            )
        self.path, self.every, self.command = path, int(every), command
        self.guard = StopGuard().__enter__()
        self.last = None
        self.saved = 0

    def offer(self, state, steps):
        if self.due(steps):
            self.write(state, steps)
        self.exit_if_stopped(steps)

    def due(self, steps):
        """True when a save is due at ``steps``: ``every`` steps since the last, or a signal
        came."""
        if self.last is None:
            self.last = steps
        return bool(self.guard.stop) or bool(self.every and steps - self.last >= self.every)

    def rearm(self):
        self.guard.rearm()

    def stopping(self):
        return self.guard.stop is not None

    # the last checkpoint any case wrote in this process, (path, steps): what a run that blows up
    # tells its user to resume from (femdem.io.case)
    latest = None

    def write(self, state, steps):
        """Save ``state`` now (None: this rank writes nothing, under MPI only rank 0 writes)."""
        if state is not None:
            save(self.path, state, self.command)
        self.last, self.saved = steps, self.saved + 1
        Checkpoints.latest = (self.path, steps)

    def write_parts(self, comm, main, part, steps):
        """Save a set of per-rank parts (``save_parts``; collective): ``main`` on rank 0
        (None elsewhere), ``part`` on every rank."""
        save_parts(comm, self.path, main, part, self.command)
        self.last, self.saved = steps, self.saved + 1
        Checkpoints.latest = (self.path, steps)

    def offer_parts(self, comm, main, part, steps):
        """``offer`` for a set of per-rank parts (collective): saved when due on any rank;
        after a signal on any rank, saved and every rank exits."""
        self.offer_together(comm, steps, lambda: self.write_parts(comm, main, part, steps))

    def offer_together(self, comm, steps, save):
        """``offer`` for a run on the ranks of ``comm`` (collective): when a save is due on any
        rank, every rank calls ``save()`` (which writes through this object); after a signal on
        any rank (which makes a save due there), every rank then exits."""
        if not comm.allreduce(int(self.due(steps))):
            return
        save()
        stop = comm.allreduce(int(self.stopping()))
        self.exit_if_stopped(
            steps,
            (self.guard.stop or "a signal on another rank") if stop else None,
            quiet=comm.rank != 0,
        )

    def exit_if_stopped(self, steps, stop=None, quiet=False):
        """After a signal (or ``stop``: a signal on another rank), release the guard and exit
        with a message saying how to resume (``quiet``: exit code 1 without it, for ranks
        other than 0)."""
        stop = stop or self.guard.stop
        if stop:
            self.close()
            raise SystemExit(
                1
                if quiet
                else f"stopped by {stop} at step {steps}: checkpoint written to {self.path}; "
                "run the same command with --resume to continue."
            )

    def close(self):
        self.guard.__exit__(None, None, None)
