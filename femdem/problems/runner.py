"""The loop a long run goes round, shared by the pile and the element tests: take the next
steps, make a record when one is due, offer a checkpoint, and go on until a record says the
run is done.

What is stepped is the run's own business (a Simulation, a spread DEM or a Coupling: each
takes ``step(n)`` and keeps its ``time``); so is what a record holds. A checkpoint is offered
only between records, where the run's state is whole, and the offer is also where a signal
(SIGTERM, Ctrl-C) stops the run after its last save (``femdem.io.checkpoint.Checkpoints``)."""


def run_records(advance, record, every=1, k=0, offer=None):
    """Go round until a record is done; returns the units taken in all (``k`` included).

    Parameters
    ----------
    advance : callable(k) -> int
        Takes the run's next steps, at most to the next record, ``k`` the units done so far
        (a unit is what the run counts in: a continuum step, a block of DEM steps); returns
        the units it took (collective under MPI, as the run is).
    record : callable(k) -> bool
        Makes the record due after ``k`` units; returns True when the run is done.
    every : int
        Units from one record to the next (a record falls where ``k`` is a multiple of it).
    k : int
        The units done before (a resumed run's).
    offer : callable(k), optional
        Offers a checkpoint after a record that did not end the run."""
    if every < 1:
        raise ValueError(f"run_records: 'every' must be at least 1 unit, got {every}")
    while True:
        k += advance(k)
        if k % every:
            continue
        if record(k):
            return k
        if offer is not None:
            offer(k)
