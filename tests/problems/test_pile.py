"""The pile problem's pieces: the input it refuses (before any long work), the sector far
field's grids and meshes, the carved rock."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from mpi4py import MPI

from femdem.continuum.fdm_grid import sector_grid
from femdem.dem.sample import Sample
from femdem.errors import InputError
from femdem.problems.calibration import Calibration
from femdem.problems.pile import coupling_n_sub, same_scene
from femdem.problems.pile_build import carve, chamber_bcs, check_mesh_tags, sector_porosity
from femdem.problems.pile_ranks import DemOnRoot, DemSpread, placement
from femdem.problems.pile_scene import PAPER, PileScene


@pytest.mark.parametrize(
    "change,match",
    [
        (dict(sector=45.0), "sector"),
        (dict(dem_radius=0.8), "dem_radius"),
        (dict(velocity=20.0), "inertial number"),
        (dict(dem_depth=1.5), "dem_depth"),
        (dict(chamber_radius=2.0), "chamber"),
        (dict(surcharge=-1.0), "surcharge"),
        (dict(outer="free"), "outer"),
        (dict(sample_radius=1.5), "sample_radius"),
        (dict(sample_depth=3.0), "sample_depth"),
    ],
)
def test_bad_input_is_named(change, match):
    with pytest.raises(InputError, match=match):
        PileScene(**change).check()


def test_defaults_pass_and_inertial_number():
    sc = PileScene()
    sc.check()
    d50 = sc.d50
    assert d50 == pytest.approx(2 * 116.5e-6)
    assert sc.inertial_number(1e5) == pytest.approx(0.5 / 1e-3 * d50 / math.sqrt(1e5 / 2556.0))


@pytest.mark.parametrize("angle", [90.0, 180.0, 360.0])
def test_sector_grid_covers_the_sector(angle):
    rs, zs = np.linspace(0.1, 1.0, 5), np.linspace(0.0, 1.0, 4)
    g = sector_grid(rs, zs, angle, nt=8)
    nodes_theta = 8 if angle == 360.0 else 9  # the full circle's seam is glued
    assert g.n_nodes == rs.size * nodes_theta * zs.size
    rng = np.random.default_rng(1)
    r = rng.uniform(0.12, 0.98, 200)
    t = rng.uniform(0.0, math.radians(angle), 200)
    pts = np.c_[r * np.cos(t), r * np.sin(t), rng.uniform(0.01, 0.99, 200)]
    cells, _ = g.locate_cells(pts)
    assert np.all(cells >= 0)
    # the symmetry faces are where they should be
    if angle < 360.0:
        assert np.allclose(g.x[g.face_nodes("ysym"), 1], 0.0)
        sym2 = g.x[g.face_nodes("sym2")]
        assert np.allclose(sym2[:, 0] if angle == 90.0 else sym2[:, 1], 0.0, atol=1e-12)


def test_carve_keeps_whole_grains_and_their_bonds():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (300, 3))
    r = np.full(300, 0.03)
    bonds = np.array([[i, i + 1] for i in range(299)])
    s = Sample(x, r, np.zeros(3), np.ones(3), 0.5, bonds=bonds)
    xk, rk, bk, _ = carve(s, 0.8, 90.0, np.zeros(3))
    assert np.all(np.hypot(xk[:, 0], xk[:, 1]) + rk <= 0.8)
    kept = np.flatnonzero(np.hypot(x[:, 0], x[:, 1]) + r <= 0.8)
    assert len(xk) == kept.size
    # a bond survives when both ends are kept, renumbered to the kept grains
    pos = {k: n for n, k in enumerate(kept)}
    want = [[pos[a], pos[b]] for a, b in bonds if a in pos and b in pos]
    assert bk.tolist() == want


def test_carve_nests_zones_of_several_sizes_in_one_sample():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 1, (400, 3))
    r = rng.uniform(0.01, 0.04, 400)
    s = Sample(x, r, np.zeros(3), np.ones(3), 0.5)
    big, _, _, _ = carve(s, 0.9, 90.0, np.zeros(3))
    small, rs, _, _ = carve(s, 0.6, 90.0, np.zeros(3), z0=0.4)
    assert np.all(small[:, 2] - rs >= 0.4) and np.all(
        np.hypot(small[:, 0], small[:, 1]) + rs <= 0.6
    )
    # every grain of the smaller, shallower zone is a grain of the larger one, where it was
    assert {tuple(p) for p in small} <= {tuple(p) for p in big}
    want = (np.hypot(x[:, 0], x[:, 1]) + r <= 0.6) & (x[:, 2] - r >= 0.4)
    assert len(small) == int(want.sum()) > 0


def test_sector_porosity_of_a_single_sphere():
    x, r = np.array([[0.5, 0.5, 0.5]]), np.array([0.1])
    phi = sector_porosity(x, r, 1.0, 0.0, 1.0, 90.0)
    assert phi == pytest.approx(1 - (4 / 3 * math.pi * 1e-3) / (math.pi / 4))


def test_mesh_whose_tags_do_not_match_is_refused(tmp_path):
    from femdem.coupling import Overlap, cylinder_core
    from meshes import load, pile_chamber

    comm = MPI.COMM_SELF
    md = load(
        pile_chamber.build(
            R=0.01,
            H=0.01,
            r_dem=0.002,
            d_dem=0.004,
            t=0.001,
            size=0.001,
            angle=90.0,
            path=str(tmp_path / "c.msh"),
            comm=comm,
        ),
        comm,
    )
    check_mesh_tags(md, Overlap(cylinder_core(0.002, 0.006), thickness=0.001), comm)  # this scene's
    with pytest.raises(InputError, match="outside the region their tag names"):
        check_mesh_tags(md, Overlap(cylinder_core(0.003, 0.006), thickness=0.001), comm)


def test_outer_stress_frees_the_outer_face():
    assert ("fixed", "outer") in chamber_bcs(90.0, "base")
    bcs = chamber_bcs(90.0, "base", outer="stress")
    assert [b for b in bcs if b[1] == "outer"] == [] and ("fixed", "base") in bcs


def test_surcharge_is_a_dead_load_on_the_surface_grains(tmp_path):
    """The surcharge replaces the platen by constant forces summing to q times the top area,
    on grains of the top layer (each seen from above), and the consolidated rock stays at
    rest under it."""
    from femdem.problems.pile_build import Rock

    sc = PileScene(
        scale=2.5,
        dem_radius=1.6,
        dem_depth=2.5,
        chamber_radius=5.0,
        chamber_height=6.0,
        surcharge=1e5,
    )
    R, H, t, Rc, Hc = sc.lengths()
    rock = Rock(sc, R, H, z_top=Hc, cache_dir=str(tmp_path))
    rock.consolidate()
    p = rock.sim.p
    fz = p.f_ext[:, 2]
    assert np.all(p.f_ext[:, :2] == 0) and np.all(fz <= 0)
    assert fz.sum() == pytest.approx(-sc.surcharge * rock.area_top(), rel=1e-12)
    loaded = fz < 0
    assert loaded.sum() == rock.surcharge_grains > 10
    top = p.x[:, 2] + p.r
    assert np.all(top[loaded] > top.max() - 2.5 * sc.d50)  # the top layer, not grains below it
    kinetic = 0.5 * float(np.sum(p.m * np.sum(p.v**2, axis=1)))
    rock.sim.run(2000)
    assert 0.5 * float(np.sum(p.m * np.sum(p.v**2, axis=1))) < max(kinetic, 1e-12) * 10
    # no settling through the rock
    assert top.max() - float(np.max(p.x[:, 2] + p.r)) < 0.01 * sc.d50


def test_a_grain_thrown_over_the_shell_is_not_in_it():
    from types import SimpleNamespace

    from mpi4py import MPI

    from femdem.coupling import Overlap, cylinder_core
    from femdem.problems.pile_record import PileRecorder

    ov = Overlap(cylinder_core(1e-3, 0.0), thickness=0.3e-3)
    # in the core
    x = np.array(
        [
            [1.25e-3, 0.0, 2e-3],  # in the shell, below the top: counts
            [1.25e-3, 0.0, 5e-3],  # over the shell, in the air: does not
            [0.5e-3, 0.0, 2e-3],
        ]
    )
    # (the rock: its positions, flags and owned rows are all the check reads)
    sim = SimpleNamespace(
        p=SimpleNamespace(x=x, flags=np.zeros(3, np.int64)),
        domain=SimpleNamespace(owned_rows=lambda: 3),
    )
    rec = PileRecorder(
        PileScene(), bonds0=0, tip0=0.0, surface0=0.0, z_top=3e-3, comm=MPI.COMM_SELF, overlap=ov
    )
    assert rec.free_grains_in_shell(sim) == 1
    # the bridging handshake ties its shell grains without
    # driving them: they are the shell, not intruders
    rec.cp = SimpleNamespace(port=SimpleNamespace(rows=lambda: np.array([0])))
    assert rec.free_grains_in_shell(sim) == 0


def test_the_bridging_pile_takes_the_asked_sub_cycling():
    """A pile's --n-sub reaches its coupling with either handshake (the bridging pile took 1
    whatever it was asked); unasked, the bridging tie acts at every DEM step and the layer
    takes the most its continuum allows."""
    assert coupling_n_sub(PileScene(n_sub=4), "bridging") == 4
    assert coupling_n_sub(PileScene(n_sub=4), "layer") == 4
    assert coupling_n_sub(PileScene(), "bridging") == 1
    assert coupling_n_sub(PileScene(), "layer") is None


def test_a_checkpoint_older_than_a_field_resumes_at_the_value_it_ran_with():
    """A scene field added later (mass_scaling) that a checkpoint does not name counts as at
    the value that keeps the saved run as it was, not at today's default."""
    saved = dataclasses.asdict(PileScene())
    del saved["mass_scaling"]
    assert same_scene(saved, PileScene(mass_scaling=0.0))
    assert not same_scene(saved, PileScene(mass_scaling=1.5))
    assert same_scene(dataclasses.asdict(PileScene(mass_scaling=1.5)), PileScene(mass_scaling=1.5))
    assert not same_scene({**saved, "glue": 1.0}, PileScene(mass_scaling=0.0))
    assert not same_scene(None, PileScene())


def test_bad_elastic_test_size_is_named():
    with pytest.raises(InputError, match="elastic_axes"):
        PileScene(elastic_axes=4).check()
    with pytest.raises(InputError, match="elastic_edge"):
        PileScene(elastic_edge=2.0).check()


def test_bad_given_far_field_is_named():
    with pytest.raises(InputError, match="far_E"):
        PileScene(far_E=-1.0).check()
    with pytest.raises(InputError, match="far_nu"):
        PileScene(far_E=3e8, far_nu=0.7).check()


def test_given_far_field_constants_skip_the_measurement():
    el = Calibration(PileScene(far_E=3e8, far_nu=0.2), cache_dir=None).far_field()
    assert el == {"E": 3e8, "nu": 0.2, "given": True}


def test_every_field_is_checked_when_the_scene_is_made():
    """NaN, inf and a value below its range in any numeric field, or a number for a word, are
    refused by the field's name at construction, before check() or any build."""
    import dataclasses

    for f in dataclasses.fields(PileScene):
        bad = (
            [3]
            if f.type is str
            else [float("nan"), float("inf"), PileScene.RANGES[f.name][0] - 1.0, "2"]
        )
        for v in bad:
            with pytest.raises(InputError, match=f"'{f.name}'"):
                PileScene(**{f.name: v})


def test_the_paper_preset_is_the_papers_scene():
    """S = 1 (D / d50 about 8.6), a quarter of a 3 D x 8 D zone, 5 D deep: about 4.3e4 grains and
    9.4e5 DEM steps at 1 m/s, the figures the pile study plans with."""
    scene = PileScene(**PAPER)
    scene.check(all_dem=False)
    cost = scene.estimate()
    assert 8.0 < scene.diameter / scene.d50 < 9.0
    assert (scene.sector, scene.dem_radius, scene.dem_depth, scene.depth) == (90.0, 3.0, 8.0, 5.0)
    assert 3.5e4 < cost["grains"] < 5.5e4 and 8e5 < cost["steps"] < 1.1e6


def test_one_rank_keeps_the_dem_on_rank_0_even_when_asked_to_spread():
    for asked in (False, True):
        where = placement(MPI.COMM_SELF, asked)
        assert isinstance(where, DemOnRoot)
        assert where.here and not where.spread and where.spread_over == 0


def test_the_placements_split_a_run_state_and_take_it_back():
    # (a rock is a container of its Simulation here: the placements only pass it on)
    sim, coupling = object(), {"shell": [1, 2]}
    rock = SimpleNamespace(sim=sim)
    main, part = DemOnRoot(MPI.COMM_SELF).split(sim, rock, coupling)
    assert part is None and main == {"rock": rock, "coupling": coupling, "spread": 0}
    back = DemOnRoot(MPI.COMM_SELF).restore({**main, "k": 3})
    assert back[0] is rock and back[1] is sim and back[2]["k"] == 3 and back[3] is coupling
    main, part = DemSpread(MPI.COMM_SELF).split(sim, rock, coupling)
    # rank 0's file holds no DEM when it is spread: every rank saves its own part
    assert main == {"rock": None, "coupling": None, "spread": 1}
    assert part["dem"] is sim and part["coupling"] is coupling
