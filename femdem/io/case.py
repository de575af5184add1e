"""What every case script shares: the MPI communicator, rank-0-only output, the results folder."""

import argparse
import json
import os
import sys
import time

from ..errors import InputError, InstabilityError


class Parser(argparse.ArgumentParser):
    """An ArgumentParser that keeps the options it was given as ``options`` (argparse's
    actions: flags, dest, type, default), which argparse itself keeps only privately."""

    def add_argument(self, *args, **kwargs):
        action = super().add_argument(*args, **kwargs)
        self.__dict__.setdefault("options", []).append(action)
        return action


class Case:
    """``Case(name, description)`` parses the common options (``--out``, ``--quiet``) plus any
    added with ``case.parser.add_argument`` before ``case.parse()``. Only rank 0 prints or writes.
    ``smoke``: {option dest: value} of the case's smallest run, given by ``--smoke`` (options
    given beside it still win)."""

    def __init__(self, name, description, comm=None, smoke=None):
        self.name = name
        self._smoke = dict(smoke) if smoke is not None else None
        if comm is None:
            raise InputError(
                f"Case {name!r}: pass comm= (MPI.COMM_WORLD: every rank mpirun started runs the "
                "case)."
            )
        self.comm = comm
        self.rank = self.comm.rank
        self.parser = Parser(description=description)
        self.parser.add_argument(
            "--out", default=os.path.join("results", name), help="results folder"
        )
        self.parser.add_argument("--quiet", action="store_true", help="no progress bar")
        if self._smoke is not None:
            self.parser.add_argument(
                "--smoke",
                action="store_true",
                help="the smallest run, the one the tests use ("
                + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in self._smoke.items())
                + ")",
            )
        self.t0 = time.perf_counter()
        _report_input_errors_by_name(name, self.rank)
        # Numba configured here, once per case: OpenMP threads, one pool per rank sharing the
        # node's cores rather than oversubscribing (an explicit NUMBA_NUM_THREADS is kept)
        import numba

        from ..numba_setup import configure

        threads = None
        if "NUMBA_NUM_THREADS" not in os.environ:
            threads = max(
                1, min(numba.config.NUMBA_NUM_THREADS, (os.cpu_count() or 1) // self.comm.size)
            )
        configure(threads=threads)

    def add_checkpoint_options(self):
        """``--checkpoint-every`` (steps) and ``--resume``: the case saves its whole state to
        <out>/checkpoint.pkl (and on SIGTERM or Ctrl-C) and resumes from it."""
        self.parser.add_argument(
            "--checkpoint-every",
            type=int,
            default=0,
            help="save the run's state every this many steps (0: only when stopped by a signal)",
        )
        self.parser.add_argument(
            "--resume", action="store_true", help="continue from <out>/checkpoint.pkl (bit for bit)"
        )

    def checkpoints(self, name="checkpoint.pkl", missing_ok=False):
        """The case's Checkpoints for <out>/``name`` from --checkpoint-every; with --resume,
        the saved state as well (else None; also None for a missing file with
        ``missing_ok``: a run of the case that had not started). Returns (checkpoints, state)."""
        from .checkpoint import Checkpoints, load, load_part

        path = self.path(name)
        resume = self.args.resume and not (missing_ok and not os.path.exists(path))
        defaults = {a.dest: a.default for a in self.parser.options}
        state = load(path, self.command(), defaults) if resume else None
        # a run spread over the ranks: each rank its own part too
        if state is not None and "parts" in state:
            state["part"] = load_part(self.comm, path, state)
        return Checkpoints(path, self.args.checkpoint_every, self.command()), state

    # options that may change between a run and its resumption
    RESUMABLE = ("resume", "checkpoint_every", "quiet", "out")

    def command(self):
        """The parsed options that make a run what it is ({dest: value}, without RESUMABLE):
        what a checkpoint records, and what --resume must repeat."""
        return {k: v for k, v in sorted(vars(self.args).items()) if k not in self.RESUMABLE}

    def parse(self, argv=None):
        argv = sys.argv[1:] if argv is None else list(argv)
        if self._smoke is not None and "--smoke" in argv:
            unknown = [k for k in self._smoke if k not in {a.dest for a in self.parser.options}]
            if unknown:
                raise InputError(
                    f"Case {self.name!r}: smoke values for options it does not have: {unknown}"
                )
            self.parser.set_defaults(**self._smoke)
        listing = os.environ.get("FEMDEM_LIST_ARGUMENTS")
        if listing:  # the property test's question: which arguments, of which types (then stop)
            if self.rank == 0:
                with open(listing, "w") as fh:
                    json.dump(self.arguments(), fh)
            sys.exit(0)
        self.args = self.parser.parse_args(argv)
        self.out = self.args.out
        problem = None
        if self.rank == 0:
            try:
                os.makedirs(self.out, exist_ok=True)
                if not os.access(self.out, os.W_OK | os.X_OK):
                    problem = "it cannot be written"
            except OSError as e:
                problem = f"it cannot be made ({e.strerror or e})"
        problem = self.comm.bcast(problem, root=0)
        if problem:
            raise InputError(
                f"{self.name}: --out {self.out!r}: {problem}; give a folder you can write."
            )
        if getattr(self.args, "resume", False):  # before any work: is there anything to resume?
            import glob

            found = self.comm.bcast(
                bool(
                    glob.glob(
                        os.path.join(glob.escape(self.out), "**", "checkpoint.pkl"), recursive=True
                    )
                )
                if self.rank == 0
                else None,
                root=0,
            )
            if not found:
                raise InputError(
                    f"{self.name}: --resume: no checkpoint under --out {self.out!r}; run without "
                    "--resume "
                    "first (with --checkpoint-every N), or give the --out of the run to resume."
                )
        if self.rank == 0:
            from ..portable import portability_warning

            said = portability_warning()
            if said:
                self.print(f"{self.name}: warning: {said}")
        return self.args

    def arguments(self):
        """The case's options as records {flag, type ("int", "float", "str" or None for a
        switch), nargs, choices, default}: what tests/cases/test_argument_properties.py feeds
        bad values to."""
        rows = []
        for a in self.parser.options:
            if not a.option_strings or a.dest in ("help",):
                continue
            kind = (
                getattr(a.type, "__name__", None)
                if a.type is not None
                else (None if a.nargs == 0 else "str")
            )
            rows.append(
                {
                    "flag": max(a.option_strings, key=len),
                    "type": kind,
                    "nargs": a.nargs,
                    "choices": list(a.choices) if a.choices is not None else None,
                    "default": a.default
                    if isinstance(a.default, (int, float, str, list, type(None)))
                    else None,
                }
            )
        return rows

    def wait(self, poll_s=0.05):
        """Barrier on every rank that sleeps while it waits (``poll_s``, s): MPICH's blocking
        collectives spin a core at 100 %, which a rank whose share finished early would take
        from the ranks still running theirs."""
        if self.comm.size == 1:
            return
        req = self.comm.Ibarrier()
        while not req.Test():
            time.sleep(poll_s)

    def gather(self, obj, root=0, poll_s=0.05):
        """``comm.gather(obj, root)`` (collective) after ``wait``: the idle ranks sleep."""
        self.wait(poll_s)
        return self.comm.gather(obj, root=root)

    def path(self, name):
        return os.path.join(self.out, name)

    def print(self, *a, **kw):
        if self.rank == 0:
            print(*a, **kw, flush=True)

    def elapsed(self):
        return time.perf_counter() - self.t0


def _report_input_errors_by_name(name, rank):
    """A case refused by an InputError, or stopped by an InstabilityError (a blow-up, with the
    checkpoint it leaves), ends with its message and exit status 1, not a traceback: the
    message names the parameter or the grain and the fix, the traceback would bury it (on
    rank 0 only; every rank exits). Any other error keeps its traceback."""
    previous = sys.excepthook
    # one hook, however many cases a process makes
    if getattr(previous, "femdem_case", None) is not None:
        previous = previous.femdem_case

    def hook(kind, value, tb):
        if issubclass(kind, (InputError, InstabilityError)):
            if rank == 0:
                text = str(value)
                print(
                    text if text.startswith(f"{name}:") else f"{name}: {text}",
                    file=sys.stderr,
                    flush=True,
                )
                if issubclass(kind, InstabilityError):
                    from .checkpoint import Checkpoints

                    kept = Checkpoints.latest
                    print(
                        f"{name}: "
                        + (
                            f"the last checkpoint, from step {kept[1]} before it, is kept at "
                            f"{kept[0]} "
                            "(--resume continues it under the same options; a mended option starts "
                            "afresh)."
                            if kept
                            else "no checkpoint was written before it (--checkpoint-every N "
                            "keeps one)."
                        ),
                        file=sys.stderr,
                        flush=True,
                    )
            return
        previous(kind, value, tb)

    hook.femdem_case = previous
    sys.excepthook = hook
