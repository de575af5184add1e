"""The layer (PFC-FLAC style) handshake through the back-end interface: patch test, rigid
motions, the coupled energy ledger and sub-cycling, on a matched simple-cubic lattice."""

import numpy as np
import pytest
from lattices import D, cube, lattice, lattice_sim

from femdem.coupling import Coupling, Overlap, box_core
from femdem.errors import InputError, InstabilityError

FACES = ["x0", "x1", "y0", "y1", "z0", "z1"]
GRAD = np.array([[-1e-4, 0.2e-4, 0.0], [0.2e-4, -2e-4, 0.1e-4], [0.0, 0.1e-4, -1.5e-4]])


def block(nf, bcs=(), mode="static", kn_factor=1.0, local_damping=0.7, backend="fdm", **coupling):
    """nf^3 free grains in a one-grain shell, in a continuum box 3 zones (h = d) beyond the
    shell on each side; the core's void is [3d, (nf + 3)d]^3, shell centres at zone centres."""
    n = nf + 6
    c = cube(n, backend, bcs=bcs, mode=mode)
    p = lattice([2 * D] * 3, (nf + 2,) * 3, overlap=2e-3)  # pre-compressed: no contact opens
    sim = lattice_sim(p, local_damping=local_damping)
    if kn_factor != 1.0:
        sim.law.params[0] *= kn_factor
        sim.state_changed()
        sim.set_dt(None)
    ov = Overlap(box_core([3 * D] * 3, [(nf + 3) * D] * 3), thickness=D)
    return Coupling(sim, c, ov, **coupling), lattice([2 * D] * 3, (nf + 2,) * 3).x, ov


@pytest.mark.parametrize("backend", ["fdm", "fem"])
def test_patch_affine_field_through_the_dem_core(backend):
    """Affine u on the box faces: the DEM core follows within 1.5 % of the largest
    displacement. Not exact for this handshake: shell forces act at the shell centres, half
    a zone from the void face, so the void-face zones carry a different stress (FDM measured
    0.3 %, 0.8 %, 1.0 % for cores of 2, 4, 8 grains a side; asserted on 4, where the
    structured FEM mesh gives 1.07 %)."""
    cp, x_ref, ov = block(
        4, bcs=[("displacement", f, lambda X: GRAD @ X) for f in FACES], n_sub=100, backend=backend
    )
    cp.solve_static(tol=1e-7)
    p = cp.sim.p
    x0 = x_ref[p.ids]
    ua = (GRAD @ x0.T).T
    core = ov.in_core(x0)
    assert core.sum() == 64
    assert np.abs((p.x - x0)[core] - ua[core]).max() < 0.015 * np.abs(ua).max()


def test_rigid_translation_hands_over_no_force():
    shift = np.array([1e-5, -2e-5, 3e-5])
    cp, x_ref, ov = block(
        2,
        bcs=[
            ("displacement", f, lambda X: np.tile(shift[:, None], (1, X.shape[1]))) for f in FACES
        ],
        n_sub=50,
        solve_options={"tol": 1e-12},
    )
    cp.solve_static(tol=1e-8, force_tol=1e-10)
    p = cp.sim.p
    # incremental shear springs keep a trace of the transient (the core lags the shell on
    # its way): measured 1.4e-5 of the shift and 8.7e-6 of the prestress force
    assert np.abs(p.x - x_ref[p.ids] - shift).max() < 1e-4 * np.abs(shift).max()
    f0 = np.abs(cp.f0).max()
    assert f0 > 0  # the pre-compressed lattice pushes on the shell ...
    assert np.abs(cp.shell_forces()).max() < 1e-4 * f0  # ... but a translation adds nothing


def test_driven_shell_grains_do_not_push_each_other():
    cp, _, _ = block(2, bcs=[("fixed", f) for f in FACES], n_sub=10)
    cp.step()
    p = cp.sim.p
    driven = np.flatnonzero(p.flags & 4)
    free = np.flatnonzero((p.flags & 4) == 0)
    # forces on the shell come only from the free grains: they sum to minus the free grains' share
    assert np.allclose(
        (cp.shell_forces() + cp.f0).sum(axis=0),
        -p.f[free].sum(axis=0),
        atol=1e-9 * np.abs(cp.f0).max(),
    )
    assert driven.size == 4**3 - 2**3


def wave_block(**coupling):
    """The dynamic, undamped 2^3 block with a sudden traction on its top face and 30x stiffer
    DEM springs (so that one continuum step can hold several DEM steps)."""
    bcs = [("traction", "z1", 1e4), ("roller", "z0", 2), ("roller", "x0", 0), ("roller", "y0", 1)]
    cp, _, _ = block(2, bcs=bcs, mode="dynamic", kn_factor=30.0, local_damping=0.0, **coupling)
    return cp


@pytest.mark.parametrize("n_sub", [1, 2, 5])
def test_dynamic_energy_ledger_and_subcycling(n_sub):
    """A sudden traction on the top face sends a wave through the undamped coupled block:
    every sub-cycling ratio stays bounded and the coupled ledger closes within 1 %. The DEM
    springs are 30x stiffer here so that one continuum step can hold several DEM steps."""
    cp = wave_block(n_sub=n_sub)
    assert cp.n == n_sub
    steps = 600 // n_sub
    cp.run(steps)
    bal = cp.energy_balance()
    assert np.isfinite(bal["created"]) and bal["continuum_energy"] > 0
    assert abs(bal["relative_error"]) < 0.01, bal


def test_mass_scaling_caps_the_shell_springs_and_keeps_the_ledger():
    """With the shell's springs setting the step (n_sub None), mass_scaling raises the light
    nodes' masses until the springs' frequency is at most the cap (the power iteration's
    estimate, raised by its 10 % margin), so the continuum takes more DEM steps a step, and
    the undamped block's ledger still closes within 1 %."""
    plain, cp = wave_block(), wave_block(mass_scaling=0.5)
    cap = 0.5 * 2.0 / plain.c.stable_dt()
    assert plain.added_mass is None and plain.omega_shell > 1.5 * cap
    added, loaded = cp.added_mass
    assert added > 0 and loaded > 0
    assert cp.omega_shell <= np.sqrt(1.1) * cap * (1 + 1e-9)
    assert cp.n > plain.n
    cp.run(600 // cp.n)
    bal = cp.energy_balance()
    assert bal["continuum_energy"] > 0 and abs(bal["relative_error"]) < 0.01, bal


def test_bad_input_is_named():
    cp, _, _ = block(2, bcs=[("fixed", f) for f in FACES], n_sub=10)
    with pytest.raises(InputError, match="handshake"):
        Coupling(cp.sim, cp.c, cp.overlap, handshake="glue")
    with pytest.raises(InputError, match="shell"):
        Coupling(cp.sim, cp.c, Overlap(box_core([100.0] * 3, [101.0] * 3), thickness=D))
    with pytest.raises(InputError, match="n_sub <= "):
        block(2, mode="dynamic", local_damping=0.0, n_sub=1000)
    with pytest.raises(InputError, match="'mass_scaling' caps the layer handshake"):
        block(2, mode="dynamic", local_damping=0.0, handshake="bridging", mass_scaling=1.0)
    with pytest.raises(InputError, match="'mass_scaling' must be"):
        block(2, mode="dynamic", local_damping=0.0, mass_scaling=-1.0)


@pytest.mark.parametrize("backend", ["fdm", "fem"])
@pytest.mark.parametrize("handshake", ["layer", "bridging"])
def test_restart_continues_bit_for_bit(backend, handshake):
    """Run N coupled steps, save (the DEM by pickle, the coupling and continuum by state()),
    rebuild the scene, restore and run M: the same as N + M straight."""
    import pickle

    bcs = [("traction", "z1", 1e4), ("roller", "z0", 2), ("roller", "x0", 0), ("roller", "y0", 1)]
    opts = dict(
        mode="dynamic",
        kn_factor=30.0,
        local_damping=0.0,
        backend=backend,
        handshake=handshake,
        n_sub=2 if handshake == "layer" else 1,
    )
    straight, _, _ = block(2, bcs, **opts)
    straight.run(40)
    first, _, _ = block(2, bcs, **opts)
    first.run(25)
    saved = pickle.dumps({"sim": first.sim, "coupling": first.state()})
    again, _, _ = block(2, bcs, **opts)
    st = pickle.loads(saved)
    again.set_state(st["coupling"], sim=st["sim"])
    again.run(15)
    a, b = again.sim.p, straight.sim.p
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    assert np.array_equal(again.uS, straight.uS) and np.array_equal(again.vS, straight.vS)
    ea, eb = again.energy_balance(), straight.energy_balance()
    assert ea == eb


@pytest.mark.parametrize("backend", ["fdm", "fem"])
@pytest.mark.parametrize("mode", ["dynamic", "static"])
def test_substeps_in_one_compiled_call_equal_the_step_by_step_loop(monkeypatch, backend, mode):
    """The layer's DEM sub-steps run as one Simulation.run(k) call, and Coupling.run takes a
    step's last sub-steps with the next step's first; the reference takes them one
    Simulation.step() at a time and one Coupling.step() at a time, the way the coupled loop
    did before: the same grains, shell kinematics and energy books bit for bit, through list
    rebuilds (a wave through the block, or the static cycles of a squeezed one)."""
    from femdem.coupling.port import DEMPort

    if mode == "dynamic":
        bcs = [
            ("traction", "z1", 1e4),
            ("roller", "z0", 2),
            ("roller", "x0", 0),
            ("roller", "y0", 1),
        ]
        opts = dict(mode="dynamic", kn_factor=30.0, local_damping=0.0, n_sub=5)
    else:
        bcs = [("displacement", f, lambda X: GRAD @ X) for f in FACES]
        opts = dict(n_sub=20)

    def run(stepwise=False):
        cp, _, _ = block(2, bcs, backend=backend, **opts)
        calls = []
        real = cp.sim.run
        cp.sim.run = lambda k, *a, **kw: (calls.append(k), real(k, *a, **kw))[1]
        if stepwise:
            for _ in range(30):
                cp.step()
        else:
            assert cp.run(30) == 30
        return cp, calls

    fused, calls = run()
    assert max(calls) > 1  # the sub-steps did go as one call
    if mode == "dynamic":  # (one call from exchange to exchange, and the last step's own)
        assert len(calls) == 30 + 1
    monkeypatch.setattr(DEMPort, "run", lambda port, steps: [port.sim.step() for _ in range(steps)])
    single, single_calls = run(stepwise=True)
    assert max(single_calls) == 1
    assert fused.sim.rebuilds > 1 and fused.sim.rebuilds == single.sim.rebuilds
    a, b = fused.sim.p, single.sim.p
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v) and np.array_equal(a.w, b.w)
    assert np.array_equal(fused.uS, single.uS) and np.array_equal(fused.vS, single.vS)
    assert fused.energy_balance() == single.energy_balance()


@pytest.mark.parametrize("backend", ["fdm", "fem"])
def test_a_coupled_blow_up_names_the_grain_and_the_cause(backend):
    """A DEM side stepped at 4x its stable step inside a coupled block, on each back-end: the
    run stops with the grain that went first, where it was, and the step named as the cause,
    before any position turns non-finite."""
    c = cube(
        8,
        backend,
        bcs=[
            ("traction", "z1", 1e4),
            ("roller", "z0", 2),
            ("roller", "x0", 0),
            ("roller", "y0", 1),
        ],
        mode="dynamic",
    )
    sim = lattice_sim(lattice([2 * D] * 3, (4,) * 3, overlap=2e-3), allow_unstable_dt=True)
    sim.law.params[0] *= 30.0  # (stiffer grains: 4x their stable step stays within the continuum's)
    sim.state_changed()
    sim.set_dt(None)
    sim.set_dt(4.0 * sim.dt_stable)
    cp = Coupling(
        sim, c, Overlap(box_core([3 * D] * 3, [5 * D] * 3), thickness=D), handshake="layer", n_sub=1
    )
    with pytest.raises(
        InstabilityError, match=r"first grain id \d+ at \(.*likely cause the step"
    ) as err:
        cp.run(2000)
    assert "lower 'dt'" in str(err.value)
    assert np.isfinite(sim.p.x).all()
