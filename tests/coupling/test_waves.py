"""A pulse from the continuum into a matched DEM chain through the layer handshake: what it
reflects, that the coupled ledger closes, and that sub-cycling changes little."""

import pytest
from mpi4py import MPI

from femdem.reference.wave_bar import reflection


@pytest.mark.parametrize("backend", ["fdm", "fem"])
def test_layer_reflects_little_of_a_long_wave(backend):
    """lambda = 20 h: measured R = 0.26 % (FDM), 0.17 % (FEM); the ledger closes to 2e-4."""
    R, ledger, _ = reflection(20.0, 1, backend, comm=MPI.COMM_WORLD)
    assert R < 0.01
    assert abs(ledger) < 1e-3


def test_subcycling_changes_the_reflection_little():
    """lambda = 10 h on the FDM: n = 1, 2, 5, 10 DEM steps per continuum step all stay bounded
    and the reflected share moves by under 0.5 % of the incident energy (measured 1.42 %,
    1.20 %, 1.15 %, 1.14 %)."""
    runs = [reflection(10.0, n, "fdm", comm=MPI.COMM_WORLD) for n in (1, 2, 5, 10)]
    Rs = [r[0] for r in runs]
    assert all(0.0 <= R < 0.05 for R in Rs), Rs
    assert max(Rs) - min(Rs) < 0.005, Rs
    assert all(abs(r[1]) < 1e-3 for r in runs)


@pytest.mark.parametrize("backend", ["fdm", "fem"])
@pytest.mark.parametrize("handshake", ["layer", "bridging"])
def test_static_bar_tip_within_one_percent(backend, handshake):
    """A DEM chain on a continuum bar under an end load, relaxed: tip displacement within
    1 % of F x_tip / (E A). Measured: layer -0.63 % (FDM: the shell force reaches the
    continuum at a zone centre, so the last half zone carries half the load), -0.06 % (FEM);
    bridging +0.18 % (FDM), +0.50 % (FEM)."""
    from femdem.reference.static_bar import static_bar

    err, _ = static_bar(backend, handshake, comm=MPI.COMM_WORLD)
    assert abs(err) < 0.01
