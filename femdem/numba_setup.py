"""Numba's process-wide settings, made in one explicit call (``femdem.configure``)."""

import os

_done = {}


def configure(threads=None, threading_layer="omp"):
    """Set Numba's thread count (``threads``; None: leave it) and threading layer for this
    process. ``threading_layer``: "omp" first (default: with TBB the per-step cost of many
    short parallel regions grew step after step in our runs, OpenMP stays flat), "tbb",
    "workqueue", or None to leave Numba's choice; an explicit NUMBA_THREADING_LAYER in the
    environment always wins. The layer must be set before the first parallel kernel runs;
    a later different choice is refused. Returns the settings in force
    {"threads", "threading_layer"}."""
    import numba

    from .errors import InputError

    if threading_layer is not None:
        order = {
            "omp": ["omp", "tbb", "workqueue"],
            "tbb": ["tbb", "omp", "workqueue"],
            "workqueue": ["workqueue", "omp", "tbb"],
        }
        if threading_layer not in order:
            raise InputError(
                f"configure: 'threading_layer' must be 'omp', 'tbb', 'workqueue' or None, "
                f"got {threading_layer!r}."
            )
        if "NUMBA_THREADING_LAYER" not in os.environ:
            if (
                _done.get("layer", threading_layer) != threading_layer
                and _layer_in_use() is not None
            ):
                raise InputError(
                    f"configure: Numba already runs on the {_layer_in_use()!r} layer; choose the "
                    "threading layer before the first parallel kernel runs."
                )
            numba.config.THREADING_LAYER_PRIORITY = order[threading_layer]
        _done["layer"] = threading_layer
    if threads is not None:
        threads = int(threads)
        if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
            raise InputError(
                f"configure: 'threads' must lie in 1..{numba.config.NUMBA_NUM_THREADS} "
                f"(NUMBA_NUM_THREADS), got {threads}."
            )
        numba.set_num_threads(threads)
    return {
        "threads": numba.get_num_threads(),
        "threading_layer": _layer_in_use() or _done.get("layer"),
    }


def ensure_configured():
    """``configure()`` with its defaults unless it was called before: the first femdem object
    that runs a parallel kernel (a Simulation, a neighbour search, an FDM grid) calls this,
    so a script that never calls ``configure`` gets the same layer as one that does (Numba's
    own first choice is TBB where its library is found)."""
    if "layer" not in _done:
        configure()


def _layer_in_use():
    import numba

    try:
        return numba.threading_layer()
    except ValueError:  # no parallel kernel has run yet
        return None
