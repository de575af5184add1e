"""The particle-upscaling law (docs/theory.md: radii, u_c, g_a, g_b times S; moduli, strengths,
theta_c kept): a tiny bonded sample under isotropic compression gives the same mean stress
against volumetric strain at S = 1 and S = 4, within the scatter between random samples;
scaling the radii but not u_c and g_a (the law broken on purpose) moves the curve further.

At S = 4 the same seed gives the S = 1 packing times 4 (radius expansion is scale-free).
The S = 4 sample is loaded at the strain rate / S, the same rate in its own time (its
natural period is S times longer): these small samples are not rate-independent once the
bonds go (at the same rate the S = 4 post-peak curve differs by 0.2 of the peak, seven
times the seed scatter), so only at the same reduced rate does the comparison isolate the
scaling of the parameters. Any length of the law left unscaled shows up then."""

from dataclasses import replace

import numpy as np
import pytest

from femdem.dem.softrock import SoftRock
from femdem.problems.element_tests import TriaxialCell, isotropic, rock_sample

SIZE = 0.6e-3  # m, cube edge at S = 1 (about 180 grains)
GRID = np.linspace(0.005, 0.035, 13)  # volumetric strains compared
RATE = 400.0 / 3.0  # 1/s per axis


@pytest.fixture(scope="module")
def samples_dir(tmp_path_factory):
    return str(tmp_path_factory.mktemp("samples"))


def curve(rock, S, seed, folder):
    s = rock_sample(rock, [SIZE * S] * 3, 0.52, seed, folder)
    res = isotropic(TriaxialCell(s, rock), 100e3, GRID[-1] + 0.001, RATE / S)
    return np.interp(GRID, res["eps_v"], res["p"])


def test_upscaled_sample_gives_the_same_response(samples_dir):
    rock = SoftRock()
    big = rock.upscaled(4)
    c0 = curve(rock, 1, 0, samples_dir)
    c1 = curve(rock, 1, 1, samples_dir)
    c4 = curve(big, 4, 0, samples_dir)
    wrong = replace(big, u_c_over_d00=rock.u_c_over_d00 / 4, g_a_over_d00=rock.g_a_over_d00 / 4)
    cw = curve(wrong, 4, 0, samples_dir)
    scale = 0.5 * (c0.max() + c1.max())

    def dist(a, b):
        return float(np.sqrt(np.mean((a - b) ** 2)) / scale)

    seeds, upscaled, broken = dist(c0, c1), dist(c0, c4), dist(c0, cw)
    print(
        f"rms difference / peak: seeds {seeds:.3f}, S=4 {upscaled:.3f}, S=4 without scaling u_c, "
        f"g_a {broken:.3f}"
    )
    assert upscaled < seeds
    assert broken > seeds  # the broken law falls outside the scatter
    # below the first bond failures the response is scale-free to 2 %
    pre = GRID < 0.012
    assert np.allclose(c4[pre], c0[pre], rtol=0.02)
