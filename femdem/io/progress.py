"""A progress bar for long runs (tqdm), shown on MPI rank 0 only, with steps/s."""

import sys

from tqdm import tqdm


def progress_bar(total, desc, rank=0):
    """A tqdm bar counting steps; silent on ranks other than 0 and when stderr is not a terminal
    unless FEMDEM_PROGRESS=1."""
    import os

    show = rank == 0 and (sys.stderr.isatty() or os.environ.get("FEMDEM_PROGRESS") == "1")
    return tqdm(
        total=int(total), desc=desc, unit="step", disable=not show, mininterval=1.0, smoothing=0.1
    )
