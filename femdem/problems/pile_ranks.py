"""Where a pile run's DEM lives, and what follows from it: which ranks step and record the
rock, how the consolidated rock reaches them, and how a checkpoint is split between them.

The rock is always built and consolidated on rank 0. For the jacking it either stays there
(``DemOnRoot``: the other ranks hold their part of the far field, if any, and take part in the
collectives) or is spread over every rank in slabs (``DemSpread``: each rank steps, records and
saves its own grains). ``PileRun`` asks the placement and does not branch on it."""

from .pile_build import place_pile


class DemOnRoot:
    """The DEM on rank 0 alone (``comm`` the run's ranks)."""

    spread = False

    def __init__(self, comm):
        self.comm = comm
        self.here = comm.rank == 0  # this rank steps the DEM
        self.spread_over = 0  # the number a checkpoint keeps under "spread"

    def distribute(self, sim, rock):
        """The jacking's DEM on this rank (``sim``, rank 0's consolidated Simulation; None
        elsewhere) and where the pile goes on the rock, (surface, lowest grain under the
        pile) on the ranks that step the DEM (``place_pile``)."""
        return sim, place_pile(rock) if self.here else None

    def split(self, sim, rock, coupling_state):
        """A run state's DEM and coupling fields on rank 0, and this rank's own part (None
        here: rank 0's state is the whole)."""
        return {"rock": rock, "coupling": coupling_state, "spread": 0}, None

    def write(self, checkpoint, state, part, steps):
        """Write the run state to ``checkpoint`` (femdem.io.checkpoint.Checkpoints): one file."""
        checkpoint.write(state, steps)

    def restore(self, st):
        """From a saved run state (rank 0's; None elsewhere): the rock that replaces the
        run's, the DEM this rank steps, the loop's keys (rows, flags, counters) and this rank's
        coupling state, each None on the ranks without DEM."""
        if not self.here:
            return None, None, None, None
        return st["rock"], st["rock"].sim, st, st["coupling"]


class DemSpread:
    """The DEM spread over every rank of ``comm`` in slabs (femdem.dem.distributed)."""

    spread = True
    # the loop's keys of a run state that rank 0 hands the other ranks on a resume
    LOOP = ("rows", "warned_shell", "overlap_max", "k", "wall_s", "jack_s", "finished")

    def __init__(self, comm):
        self.comm = comm
        self.here = True
        self.spread_over = comm.size

    def distribute(self, sim, rock):
        """The consolidated rock (rank 0's ``sim``) spread over the ranks, and the pile placed
        on the whole rock before (collective)."""
        from ..dem.distributed import DistributedSimulation

        placement = self.comm.bcast(place_pile(rock) if self.comm.rank == 0 else None, root=0)
        part = DistributedSimulation.spread(self.comm, sim if self.comm.rank == 0 else None)
        part.on_outgrown = "flag"
        return part, placement

    def split(self, sim, rock, coupling_state):
        """Rank 0's state keeps no DEM (each rank saves its own part with its coupling)."""
        main = {"rock": None, "coupling": None, "spread": self.comm.size}
        return main, {"dem": sim, "coupling": coupling_state}

    def write(self, checkpoint, state, part, steps):
        """Write rank 0's state and every rank's part (collective)."""
        checkpoint.write_parts(self.comm, state, part, steps)

    def restore(self, st):
        """This rank's part of the DEM attached to the ranks, the loop's keys (rank 0's, on
        every rank) and this rank's coupling state; the rock is not replaced (None: the run
        keeps the one it started from; collective)."""
        sim = st["part"]["dem"].attach(self.comm)
        sim.on_outgrown = "flag"
        root = self.comm.rank == 0
        # (.get: a state saved before "jack_s" was kept has none)
        loop = self.comm.bcast({k: st.get(k) for k in self.LOOP} if root else None, root=0)
        return None, sim, loop, st["part"]["coupling"]


def placement(comm, spread_dem):
    """The placement of a pile run's DEM: spread when asked for and there is more than one
    rank, else on rank 0."""
    if spread_dem and comm.size > 1:
        return DemSpread(comm)
    return DemOnRoot(comm)
