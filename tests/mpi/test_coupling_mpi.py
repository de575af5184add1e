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
