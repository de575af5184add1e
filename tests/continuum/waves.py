"""The one-dimensional P-wave check shared by the FEM and FDM tests."""

import numpy as np
import pytest

X0, WIDTH, AMP = 5.0, 1.0, 1e-4  # a right-going Gaussian pulse centred at x0 (m)
PROBES = (8.0, 12.0)


def pulse(x, cp):
    """Displacement and velocity (x components) of the right-going pulse at nodes x (m)."""
    g = AMP * np.exp(-(((x - X0) / WIDTH) ** 2))
    return g, cp * 2 * (x - X0) / WIDTH**2 * g


def run_and_check(c, cp, dt, emb, absorbing):
    """Step ``c`` until the pulse has left a 20 m bar; assert the speed between the probes
    (within 1 %) and the energy left (all of it, or < 5 % with an absorbing end)."""
    hist = []
    for k in range(int(19.0 / cp / dt)):
        c.advance(dt)
        if k == 0:
            e0 = c.energy()["kinetic"] + c.energy()["strain"]
        hist.append(c.displacement_at(emb)[:, 0])
    U = np.array(hist)

    def peak_time(col):
        i = int(np.argmax(col))
        y0, y1, y2 = col[i - 1 : i + 2]
        return (i + 1 + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)) * dt

    speed = (PROBES[1] - PROBES[0]) / (peak_time(U[:, 1]) - peak_time(U[:, 0]))
    assert speed == pytest.approx(cp, rel=0.01)
    e = c.energy()
    left = (e["kinetic"] + e["strain"]) / e0
    if absorbing:
        assert left < 0.05  # reflected share of the incident energy
        assert left + e["dissipated"] / e0 == pytest.approx(1.0, abs=1e-3)  # the ledger closes
    else:
        assert left == pytest.approx(1.0, abs=1e-9)
