"""The coupling under mpirun -n 2 (DEM on rank 0, FEM distributed over both ranks) gives the
same answers as on one rank: the pulse across the overlap for both handshakes, and the
static bar by dynamic relaxation."""

from mpi4py import MPI

from femdem.reference.static_bar import static_bar
from femdem.reference.wave_bar import reflection


def test_wave_across_the_overlap_on_two_ranks_equals_one_rank():
    world = MPI.COMM_WORLD
    assert world.size == 2
    for handshake, direction in [("bridging", "c2d"), ("bridging", "d2c"), ("layer", "c2d")]:
        # the distributed run first: its rank 0 writes the mesh file the serial runs reuse
        R2, ledger2, _ = reflection(10.0, 1, "fem", handshake, direction, comm=world)
        R1, ledger1, _ = reflection(10.0, 1, "fem", handshake, direction, comm=MPI.COMM_SELF)
        assert abs(R2 - R1) <= 1e-8 * R1, (handshake, direction, R2, R1)
        assert abs(ledger2) < 1e-5
        if handshake == "bridging":
            assert R2 < 0.01


def test_static_bar_on_two_ranks_equals_one_rank():
    err2, steps2 = static_bar("fem", "bridging", comm=MPI.COMM_WORLD)
    err1, steps1 = static_bar("fem", "bridging", comm=MPI.COMM_SELF)
    assert steps2 == steps1 and abs(err2 - err1) < 1e-8
    assert abs(err2) < 0.01


def test_wave_across_the_overlap_with_the_chain_spread_equals_the_chain_on_rank_zero():
    """The DEM chain in slabs over both ranks (the pulse crosses the ranks' cut inside the
    DEM) against the chain on rank 0, the same continuum: a linear chain, so no chaos; the
    sums over the shell and the ledger differ only in their order."""
    world = MPI.COMM_WORLD
    for backend, handshake, direction in [
        ("fem", "bridging", "c2d"),
        ("fem", "bridging", "d2c"),
        ("fdm", "layer", "d2c"),
    ]:
        R0, ledger0, _ = reflection(10.0, 1, backend, handshake, direction, comm=world)
        Rs, ledgers, _ = reflection(10.0, 1, backend, handshake, direction, comm=world, spread=True)
        assert abs(Rs - R0) <= 1e-10 * R0, (backend, handshake, direction, Rs, R0)
        assert abs(ledgers - ledger0) <= 1e-9, (backend, handshake, direction, ledgers, ledger0)
