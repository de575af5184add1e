"""FLAC-style explicit Lagrangian finite differences on a structured hexahedral grid (Numba).

Each hexahedral zone is covered twice by five tetrahedra (two overlays, FLAC3D's scheme).
In each tetrahedron the strain follows from Gauss' theorem (the velocity or displacement
gradient of a constant-strain tetrahedron); the volumetric part is averaged over the five
tetrahedra of an overlay (mixed discretisation, so that nearly incompressible materials do
not lock); nodal forces come from the tetrahedra's stresses, each overlay weighted by 1/2.
Nodal masses are lumped. Statics: local non-viscous damping (FLAC's alpha = 0.8) with
density scaling, stepped until the unbalanced-force ratio is small. Dynamics: central
differences with real masses; Lysmer dashpots on absorbing faces.

Runs on MPI rank 0; every rank's points go there and their values come back (the interface
stays collective).
Small strain and linear elasticity: stresses are computed from the total displacement.
"""

import math

import numpy as np
from mpi4py import MPI
from numba import njit, prange

from ..errors import InputError, in_range, positive
from ..io import records
from ..numba_setup import ensure_configured
from .base import (
    CHECK_EVERY,
    CompiledStep,
    Continuum,
    Embedding,
    Route,
    Solved,
    gather_nodes,
    outside_error,
    scatter_nodes,
)
from .bcs import boundary_conditions
from .fdm_grid import isoparametric, trilinear


def _tets():
    """Local corner indices (l = di + 2 dj + 4 dk) of the 2 x 5 tetrahedra of a hexahedron."""
    even, odd = (0, 3, 5, 6), (1, 2, 4, 7)
    out = np.zeros((2, 5, 4), np.int64)
    for o, (centre, corners) in enumerate(((odd, even), (even, odd))):
        out[o, 0] = centre
        for t, c in enumerate(corners):
            out[o, t + 1] = (c, c ^ 1, c ^ 2, c ^ 4)
    return out


TETS = _tets()


@njit(cache=True, inline="always")
def _tet_gradients(X, tet, grads):
    """Shape-function gradients of a tetrahedron (into grads (4, 3)); returns its volume."""
    p0 = tet[0]
    # rows: edge vectors from vertex 0
    a00 = X[tet[1], 0] - X[p0, 0]
    a01 = X[tet[1], 1] - X[p0, 1]
    a02 = X[tet[1], 2] - X[p0, 2]
    a10 = X[tet[2], 0] - X[p0, 0]
    a11 = X[tet[2], 1] - X[p0, 1]
    a12 = X[tet[2], 2] - X[p0, 2]
    a20 = X[tet[3], 0] - X[p0, 0]
    a21 = X[tet[3], 1] - X[p0, 1]
    a22 = X[tet[3], 2] - X[p0, 2]
    det = (
        a00 * (a11 * a22 - a12 * a21)
        - a01 * (a10 * a22 - a12 * a20)
        + a02 * (a10 * a21 - a11 * a20)
    )
    d = 1.0 / det
    # barycentric coordinates: x - p0 = A^T lambda, so grad lambda_r is column r of A^-1
    grads[1, 0] = (a11 * a22 - a12 * a21) * d
    grads[2, 0] = (a02 * a21 - a01 * a22) * d
    grads[3, 0] = (a01 * a12 - a02 * a11) * d
    grads[1, 1] = (a12 * a20 - a10 * a22) * d
    grads[2, 1] = (a00 * a22 - a02 * a20) * d
    grads[3, 1] = (a02 * a10 - a00 * a12) * d
    grads[1, 2] = (a10 * a21 - a11 * a20) * d
    grads[2, 2] = (a01 * a20 - a00 * a21) * d
    grads[3, 2] = (a00 * a11 - a01 * a10) * d
    for c in range(3):
        grads[0, c] = -(grads[1, c] + grads[2, c] + grads[3, c])
    return abs(det) / 6.0


@njit(cache=True, inline="always")
def _overlay_forces(U, tet, grads, vol, bulk, shear, F, eps, energy):
    """Forces of one overlay (``tet`` (5, 4) corner indices, its tetrahedra's gradients
    ``grads`` (5, 4, 3) and volumes ``vol`` (5)) for nodal displacements U (8, 3), added to F;
    returns ``energy`` plus the overlay's strain energy weighted 1/2. eps (5, 6): scratch."""
    vsum = 0.0
    evsum = 0.0
    for t in range(5):
        vt = vol[t]
        e00 = e11 = e22 = e01 = e02 = e12 = 0.0
        for q in range(4):
            n = tet[t, q]
            g0, g1, g2 = grads[t, q, 0], grads[t, q, 1], grads[t, q, 2]
            u0, u1, u2 = U[n, 0], U[n, 1], U[n, 2]
            e00 += u0 * g0
            e11 += u1 * g1
            e22 += u2 * g2
            e01 += 0.5 * (u0 * g1 + u1 * g0)
            e02 += 0.5 * (u0 * g2 + u2 * g0)
            e12 += 0.5 * (u1 * g2 + u2 * g1)
        eps[t, 0], eps[t, 1], eps[t, 2], eps[t, 3], eps[t, 4], eps[t, 5] = (
            e00,
            e11,
            e22,
            e01,
            e02,
            e12,
        )
        vsum += vt
        evsum += vt * (e00 + e11 + e22)
    ev = evsum / vsum  # mixed discretisation: one volumetric strain per overlay
    for t in range(5):
        tr3 = (eps[t, 0] + eps[t, 1] + eps[t, 2]) / 3.0
        d00 = eps[t, 0] - tr3
        d11 = eps[t, 1] - tr3
        d22 = eps[t, 2] - tr3
        d01, d02, d12 = eps[t, 3], eps[t, 4], eps[t, 5]
        p = bulk * ev
        s00 = 2.0 * shear * d00 + p
        s11 = 2.0 * shear * d11 + p
        s22 = 2.0 * shear * d22 + p
        s01 = 2.0 * shear * d01
        s02 = 2.0 * shear * d02
        s12 = 2.0 * shear * d12
        dev2 = d00 * d00 + d11 * d11 + d22 * d22 + 2.0 * (d01 * d01 + d02 * d02 + d12 * d12)
        energy += 0.5 * vol[t] * shear * dev2
        hv = 0.5 * vol[t]
        for q in range(4):
            n = tet[t, q]
            g0, g1, g2 = grads[t, q, 0], grads[t, q, 1], grads[t, q, 2]
            F[n, 0] -= hv * (s00 * g0 + s01 * g1 + s02 * g2)
            F[n, 1] -= hv * (s01 * g0 + s11 * g1 + s12 * g2)
            F[n, 2] -= hv * (s02 * g0 + s12 * g1 + s22 * g2)
    return energy + 0.25 * bulk * ev * ev * vsum


@njit(cache=True)
def _zone_forces(X, U, tets, bulk, shear, F, grads, vol, eps):
    """Forces (8, 3) of one zone with corners X (8, 3) for nodal displacements U (8, 3), added
    to F; returns the strain energy of the zone (both overlays, each weighted 1/2). grads
    (5, 4, 3), vol (5) and eps (5, 6) are scratch space."""
    energy = 0.0
    for o in range(2):
        for t in range(5):
            vol[t] = _tet_gradients(X, tets[o, t], grads[t])
        energy = _overlay_forces(U, tets[o], grads, vol, bulk, shear, F, eps, energy)
    return energy


@njit(cache=True)
def _zone_geometry(x, zone_nodes, tets, grads, vol):
    """Every zone's tetrahedra's shape-function gradients (into grads (n_zones, 2, 5, 4, 3),
    1/m) and volumes (into vol (n_zones, 2, 5), m^3), as ``_zone_forces`` finds them: the
    grid's reference coordinates do not move (small strain), so they are found once."""
    X = np.empty((8, 3))
    for z in range(zone_nodes.shape[0]):
        for l in range(8):
            for a in range(3):
                X[l, a] = x[zone_nodes[z, l], a]
        for o in range(2):
            for t in range(5):
                vol[z, o, t] = _tet_gradients(X, tets[o, t], grads[z, o, t])


@njit(parallel=True, cache=True)
def _internal_forces(
    grads, vol, u, zone_nodes, colors, color_start, w, tets, bulk, shear, f, nchunks
):
    """f = -K u, zone by zone, from the zones' tetrahedra's gradients and volumes
    (``_zone_geometry``): the zones of one colour share no node, so each colour's zones run
    in parallel chunks (scratch arrays allocated once per chunk)."""
    f[:] = 0.0
    energy = 0.0
    for c in range(color_start.size - 1):
        z0 = color_start[c]
        nz = color_start[c + 1] - z0
        for ch in prange(nchunks):
            U = np.empty((8, 3))
            F = np.empty((8, 3))
            eps = np.empty((5, 6))
            for q in range(z0 + ch * nz // nchunks, z0 + (ch + 1) * nz // nchunks):
                z = colors[q]
                if w[z] <= 0.0:
                    continue
                for l in range(8):
                    nl = zone_nodes[z, l]
                    for a in range(3):
                        U[l, a] = u[nl, a]
                        F[l, a] = 0.0
                e = 0.0
                for o in range(2):
                    e = _overlay_forces(
                        U, tets[o], grads[z, o], vol[z, o], bulk * w[z], shear * w[z], F, eps, e
                    )
                energy += e
                for l in range(8):
                    nl = zone_nodes[z, l]
                    for a in range(3):
                        f[nl, a] += F[l, a]
    return energy


@njit(parallel=True, cache=True)
def _update(u, v, f, fext, mass, fixed, cn, ct, nrm, alpha, visc, dt):
    """Velocity and displacement update of all nodes; returns (work of external forces,
    local and viscous damping dissipation, dashpot dissipation, 2 x kinetic energy v_old.M v_new).
    ``visc``: mass-proportional damping rate (1/s), explicit on the old velocity."""
    work = 0.0
    d_loc = 0.0
    d_dash = 0.0
    kin2 = 0.0
    for i in prange(u.shape[0]):
        m = mass[i]
        if m <= 0.0:
            continue
        vn = np.empty(3)
        F = np.empty(3)
        Fd = np.empty(3)
        for a in range(3):
            F[a] = f[i, a] + fext[i, a]
            Fd[a] = 0.0
            if alpha > 0.0 and v[i, a] != 0.0:
                Fd[a] = -alpha * abs(F[a]) if v[i, a] > 0.0 else alpha * abs(F[a])
            Fd[a] -= visc * m * v[i, a]
        rhs0 = m * v[i, 0] + dt * (F[0] + Fd[0])
        rhs1 = m * v[i, 1] + dt * (F[1] + Fd[1])
        rhs2 = m * v[i, 2] + dt * (F[2] + Fd[2])
        if cn[i] > 0.0 or ct[i] > 0.0:
            # implicit dashpot: (m I + dt C) v = rhs with C = cn n n^T + ct (I - n n^T)
            n0, n1, n2 = nrm[i, 0], nrm[i, 1], nrm[i, 2]
            rn = rhs0 * n0 + rhs1 * n1 + rhs2 * n2
            an = rn / (m + dt * cn[i])
            at = 1.0 / (m + dt * ct[i])
            vn[0] = an * n0 + (rhs0 - rn * n0) * at
            vn[1] = an * n1 + (rhs1 - rn * n1) * at
            vn[2] = an * n2 + (rhs2 - rn * n2) * at
        else:
            vn[0] = rhs0 / m
            vn[1] = rhs1 / m
            vn[2] = rhs2 / m
        for a in range(3):
            if fixed[i, a]:
                vn[a] = 0.0
        vm0 = 0.5 * (v[i, 0] + vn[0])
        vm1 = 0.5 * (v[i, 1] + vn[1])
        vm2 = 0.5 * (v[i, 2] + vn[2])
        work += dt * (fext[i, 0] * vm0 + fext[i, 1] * vm1 + fext[i, 2] * vm2)
        d_loc -= dt * (Fd[0] * vm0 + Fd[1] * vm1 + Fd[2] * vm2)
        if cn[i] > 0.0 or ct[i] > 0.0:
            vmn = vm0 * nrm[i, 0] + vm1 * nrm[i, 1] + vm2 * nrm[i, 2]
            vt2 = vm0 * vm0 + vm1 * vm1 + vm2 * vm2 - vmn * vmn
            d_dash += dt * (cn[i] * vmn * vmn + ct[i] * vt2)
        kin2 += m * (v[i, 0] * vn[0] + v[i, 1] * vn[1] + v[i, 2] * vn[2])
        for a in range(3):
            v[i, a] = vn[a]
            u[i, a] += dt * vn[a]
    return work, d_loc, d_dash, kin2


@njit(cache=True)
def fused_step(args, kick, dt, u_at, v_at, acc):
    """The coupling's continuum step on one rank (``FDMContinuum.compiled_step``): the point
    loads G^T ``kick`` (N, (n_points, 3)) in place of the last ones, one step of ``dt`` (s),
    and G u, G v at the points into ``u_at``, ``v_at``; ``acc`` carries [strain energy,
    external work, kinetic energy, dissipation] (J). The operations and their order are those
    of clear_point_forces, add_point_forces, advance, displacement_at and velocity_at."""
    grads, vol, u, v, zone_nodes, colors, color_start, w, tets, bulk, shear, f = args[:12]
    nchunks, f_bc, f_point, mass, fixed, cn, ct, nrm, damping = args[12:21]
    indptr, nodes, weights = args[21], args[22], args[23]
    nodal = np.zeros(f_point.shape)
    scatter_nodes(indptr, nodes, weights, kick, nodal)
    for i in range(f_point.shape[0]):
        for a in range(3):
            f_point[i, a] = 0.0 + nodal[i, a]
    s = _internal_forces(
        grads, vol, u, zone_nodes, colors, color_start, w, tets, bulk, shear, f, nchunks
    )
    work, d_loc, d_dash, kin2 = _update(
        u, v, f, f_bc + f_point, mass, fixed, cn, ct, nrm, 0.0, damping, dt
    )
    acc[0] = s
    acc[1] += work
    acc[2] = 0.5 * kin2
    acc[3] += d_dash + d_loc
    gather_nodes(indptr, nodes, weights, u, u_at)
    gather_nodes(indptr, nodes, weights, v, v_at)


@njit(cache=True)
def _row_bounds_and_mass(x, zone_nodes, w, tets, bulk, shear, rho, rows, mass):
    """Per-dof sum over zones of |K_zone| rows (Gershgorin) and lumped nodal masses."""
    grads = np.empty((4, 3))
    gs = np.empty((5, 4, 3))
    vs = np.empty(5)
    es = np.empty((5, 6))
    for z in range(zone_nodes.shape[0]):
        if w[z] <= 0.0:
            continue
        X = np.empty((8, 3))
        for l in range(8):
            for a in range(3):
                X[l, a] = x[zone_nodes[z, l], a]
        Kz = np.zeros((24, 24))
        for col in range(24):
            U = np.zeros((8, 3))
            U[col // 3, col % 3] = 1.0
            F = np.zeros((8, 3))
            _zone_forces(X, U, tets, bulk * w[z], shear * w[z], F, gs, vs, es)
            for l in range(8):
                for a in range(3):
                    Kz[3 * l + a, col] = -F[l, a]
        for r in range(24):
            s = 0.0
            for col in range(24):
                s += abs(Kz[r, col])
            rows[zone_nodes[z, r // 3], r % 3] += s
        for o in range(2):
            for t in range(5):
                vt = _tet_gradients(X, tets[o, t], grads)
                for q in range(4):
                    mass[zone_nodes[z, tets[o, t, q]]] += 0.5 * rho * w[z] * vt / 4.0


class FDMContinuum(Continuum):
    """Elastic continuum on a hexahedral grid (``fdm_grid.box_grid`` / ``annulus_grid`` /
    ``sphere_shell_grid``).

    Parameters
    ----------
    grid : femdem.continuum.fdm_grid grid
        Nodes, zones and named faces.
    E : float
        Young's modulus, Pa.
    nu : float
        Poisson ratio.
    rho : float, optional
        Density, kg/m^3 (default 1).
    bcs : sequence, optional
        By face name: rollers and tractions (Pa) on any face, dashpots on absorbing faces.
    mode : "static" or "dynamic", optional
        Static: stepped to equilibrium with local damping ``alpha``; dynamic: explicit steps.
    alpha : float, optional
        Local damping of the static mode (default 0.8).
    damping : float, optional
        Mass-proportional damping rate in dynamic mode, 1/s (dynamic relaxation; default 0).
    comm : MPI communicator
        The ranks that call its steps together (the grid lives on rank 0 of it).
    allow_unstable_dt : bool, optional
        Accept a step above the stable one (default False).
    """

    def __init__(
        self,
        grid,
        E,
        nu,
        rho=1.0,
        bcs=(),
        mode="static",
        alpha=0.8,
        damping=0.0,
        comm=None,
        allow_unstable_dt=False,
    ):
        ensure_configured()
        if comm is None:
            raise InputError(
                "FDMContinuum: pass comm=, the ranks that call its steps together (the grid "
                "lives on rank 0 of it): MPI.COMM_WORLD beside a distributed scene, "
                "MPI.COMM_SELF for a grid of this rank alone."
            )
        self.comm = comm
        self.grid = grid
        self.E = positive("FDMContinuum", "E", E)
        self.nu = in_range("FDMContinuum", "nu", nu, -0.99, 0.4999)
        self.rho = positive("FDMContinuum", "rho", rho)
        if mode not in ("static", "dynamic"):
            raise InputError(f"FDMContinuum: 'mode' must be 'static' or 'dynamic', got {mode!r}.")
        self.mode = mode
        self.alpha = in_range("FDMContinuum", "alpha", alpha, 0.0, 0.99)
        self.damping = positive("FDMContinuum", "damping", damping, allow_zero=True)
        self.allow_unstable = bool(allow_unstable_dt)
        self.bulk = self.E / (3 * (1 - 2 * self.nu))
        self.shear = self.E / (2 * (1 + self.nu))
        self.zone_nodes = grid.zone_nodes
        col = grid.zone_colors
        order = np.argsort(col, kind="stable")
        self.colors = order.astype(np.int64)
        self.color_start = np.searchsorted(col[order], np.arange(col.max() + 2)).astype(np.int64)
        self.w = np.ones(grid.n_zones)
        self.grads = np.empty((grid.n_zones, 2, 5, 4, 3))
        self.vol = np.empty((grid.n_zones, 2, 5))
        _zone_geometry(grid.x, self.zone_nodes, TETS, self.grads, self.vol)
        import numba

        self.nchunks = 4 * numba.get_num_threads()
        n = grid.n_nodes
        self.u = np.zeros((n, 3))
        self.v = np.zeros((n, 3))
        self.f = np.zeros((n, 3))
        self.f_bc = np.zeros((n, 3))
        self.f_point = np.zeros((n, 3))
        self.fixed = np.zeros((n, 3), np.bool_)
        self.cn = np.zeros(n)
        self.ct = np.zeros(n)
        self.nrm = np.zeros((n, 3))
        self.prescribed = []
        self.work = self.dissipated = self.d_local = 0.0
        self._kin = self._strain = 0.0
        self._node_zones = None  # the zones around each node, made when first asked
        self._mass_floor = None  # raise_mass's nodal masses, kg
        self._parse_bcs(bcs)
        self._setup_masses()

    # ------------------------------------------------------------------ set-up
    def _parse_bcs(self, bcs):
        lam_mu = (self.E * self.nu / ((1 + self.nu) * (1 - 2 * self.nu)), self.shear)
        cp = math.sqrt((lam_mu[0] + 2 * lam_mu[1]) / self.rho)
        cs = math.sqrt(lam_mu[1] / self.rho)
        self.bcs = boundary_conditions(bcs, "FDMContinuum")
        for bc in self.bcs:
            nodes = self.grid.face_nodes(bc.where)
            if bc.kind == "fixed":
                self.fixed[nodes] = True
            elif bc.kind == "roller":
                self.fixed[nodes, bc.value] = True
            elif bc.kind == "displacement":
                vals = np.asarray(bc.value(self.grid.x[nodes].T), dtype=float).T
                self.fixed[nodes] = True
                self.u[nodes] = vals
                self.prescribed.append(nodes)
            elif bc.kind == "traction":
                quads, area = self.grid.face_quads(bc.where)
                for q, A in zip(quads, area):
                    force = -bc.value * A if bc.is_pressure else bc.value * np.linalg.norm(A)
                    np.add.at(self.f_bc, q, force / 4.0)
            else:
                quads, area = self.grid.face_quads(bc.where)
                for q, A in zip(quads, area):
                    a = np.linalg.norm(A)
                    np.add.at(self.cn, q, self.rho * cp * a / 4.0)
                    np.add.at(self.ct, q, self.rho * cs * a / 4.0)
                    self.nrm[q] += A / a
                nn = np.linalg.norm(self.nrm, axis=1)
                self.nrm[nn > 0] /= nn[nn > 0][:, None]

    def _setup_masses(self):
        self._ns_nodes = None  # the cached 1/m of _nodal_solve is stale now
        n = self.grid.n_nodes
        self.rows = np.zeros((n, 3))
        self.mass = np.zeros(n)
        _row_bounds_and_mass(
            self.grid.x,
            self.zone_nodes,
            self.w,
            TETS,
            self.bulk,
            self.shear,
            self.rho,
            self.rows,
            self.mass,
        )
        if self._mass_floor is not None:  # raise_mass's floor outlives a new weight
            np.maximum(self.mass, np.where(self.mass > 0, self._mass_floor, 0.0), out=self.mass)
        self._dt = self._gershgorin_dt()
        # statics: density scaling, every node at the same unit step. Local damping adds
        # alpha |F| to the restoring force whenever the velocity opposes it, so the masses
        # carry a factor (1 + alpha) as well (without it alpha = 0.8 blew up a fine grid)
        self.static_mass = np.where(
            self.mass > 0, 1.1 * (1.0 + self.alpha) * self.rows.max(axis=1) / 4.0, 0.0
        )

    def _gershgorin_dt(self):
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(
                self.mass > 0, self.rows.max(axis=1) / np.where(self.mass > 0, self.mass, 1), 0.0
            )
        return 2.0 / math.sqrt(lam.max())

    def raise_mass(self, emb, k, omega):
        omega = positive("FDMContinuum.raise_mass", "omega", omega)
        saved = self.f_point.copy()
        self.f_point[:] = 0.0
        self.add_point_forces(emb, np.repeat(np.asarray(k, float).reshape(-1, 1), 3, axis=1))
        kappa = self.f_point[:, 0].copy()  # (rank 0 holds the grid)
        self.f_point[:] = saved
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            need = kappa / omega**2
        if not self.comm.bcast(bool(np.all(np.isfinite(need))), root=0):
            raise InputError(
                f"FDMContinuum.raise_mass: 'omega' = {omega:g} 1/s makes the nodal masses "
                "overflow; cap the frequency near the continuum's own (2 / stable_dt())."
            )
        added = loaded = 0.0
        if self.comm.rank == 0:
            free = (self.mass > 0) & ~np.all(self.fixed, axis=1) & (kappa > 0)
            up = free & (need > self.mass)
            loaded = float(self.mass[free].sum())
            added = float((need[up] - self.mass[up]).sum())
            floor = np.zeros_like(self.mass) if self._mass_floor is None else self._mass_floor
            floor[up] = need[up]
            self._mass_floor = floor
            self.mass[up] = need[up]  # in place: a compiled step holds this array
            self._ns_nodes = None
            self._dt = self._gershgorin_dt()
        return self.comm.bcast((added, loaded), root=0)

    def set_weight(self, w):
        """Scale zone stiffness and mass by w (callable of (3, n) zone centres, or a number);
        w = 0 switches a zone off (the cavity where the DEM lives)."""
        # a copy: the caller's array (e.g. the overlap's weights) must not alias the grid's
        w = np.array(
            w(self.grid.zone_centres().T) if callable(w) else np.full(self.grid.n_zones, w),
            dtype=float,
        )
        if w.size and (w.min() < 0.0 or w.max() > 1.0 or not np.all(np.isfinite(w))):
            raise InputError(
                f"FDMContinuum.set_weight: w must lie in [0, 1], got {w.min():g} to {w.max():g}."
            )
        self.w = w
        self._setup_masses()

    # ------------------------------------------------------------------ points
    def locate(self, points, previous=None, pad=0.0):
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        comm, g = self.comm, self.grid
        keep = previous is not None and comm.allreduce(
            previous.n_points == pts.shape[0], op=MPI.LAND
        )
        # the grid lives on rank 0: every rank's points go there
        route = previous.route if keep else Route(comm, np.zeros(pts.shape[0], np.int64))
        rows = route.forward(pts)
        cells = np.zeros(0, np.int64)
        reused = False
        if comm.rank == 0:
            if keep:
                cells = previous.cells
                xi = isoparametric(
                    g.x[self.zone_nodes[cells]], rows, np.full((rows.shape[0], 3), 0.5)
                )
                reused = not np.any((xi < -1e-10) | (xi > 1 + 1e-10))
            if not reused:  # some point left its zone (or a first search)
                cells, xi = g.locate_cells(rows, pad)
        out = route.backward((cells < 0).astype(np.float64), width=1)[:, 0]
        error = outside_error(comm, pts, np.flatnonzero(out > 0))
        if error is not None:
            raise error
        off = None
        if comm.rank == 0:
            nodes = self.zone_nodes[cells]
            N, _ = trilinear(xi)
            # a point on the face of an active zone may be found in the switched-off zone beside
            # it: the weights are the same; only weight on a node of no active zone is refused
            off = self.w[cells] <= 0
            for q in np.flatnonzero(off):
                off[q] = not self._on_active_zone(nodes[q][np.abs(N[q]) > 1e-12])
            off = [np.round(rows[q], 6).tolist() for q in np.flatnonzero(off)]
        off = comm.bcast(off, root=0)
        if off:
            raise InputError(
                f"locate: {len(off)} point(s) lie in switched-off zones (e.g. {off[0]}); they "
                "cannot be tied to the continuum there."
            )
        if comm.rank != 0:
            nodes, N = np.zeros((0, 8), np.int64), np.zeros((0, 8))
        n = cells.size
        return Embedding(
            route,
            np.arange(n + 1, dtype=np.int64) * 8,
            nodes.ravel(),
            N.ravel(),
            cells,
            reused=comm.bcast(reused, root=0),
        )

    def _on_active_zone(self, support):
        """Whether some active zone holds all these nodes (a point on the face, edge or corner
        of a switched-off zone that an active zone shares)."""
        if self._node_zones is None:
            order = np.argsort(self.zone_nodes.ravel(), kind="stable")
            self._node_zones = (
                order // 8,
                np.searchsorted(self.zone_nodes.ravel()[order], np.arange(self.grid.n_nodes + 1)),
            )
        zones, start = self._node_zones
        common = None
        for n in support:
            z = zones[start[n] : start[n + 1]]
            common = z if common is None else np.intersect1d(common, z)
        return common is not None and bool(np.any(self.w[common] > 0))

    def _gather(self, emb, field):
        return emb.to_points(emb.apply(field) if self.comm.rank == 0 else np.zeros((0, 3)))

    def displacement_at(self, emb):
        return self._gather(emb, self.u)

    def velocity_at(self, emb):
        return self._gather(emb, self.v)

    def add_point_forces(self, emb, f):
        rows = emb.to_rows(f)
        if self.comm.rank == 0:
            self.f_point += emb.apply_transpose(rows, self.grid.n_nodes)

    def clear_point_forces(self):
        self.f_point[:] = 0.0

    # ------------------------------------------------------------------ stepping
    def stable_dt(self):
        """2 / sqrt(lambda_max) with lambda_max from Gershgorin's bound on the zone stiffness
        rows over the lumped masses (guaranteed stable), s."""
        return self._dt

    def _step(self, dt, mass, alpha):
        s = _internal_forces(
            self.grads,
            self.vol,
            self.u,
            self.zone_nodes,
            self.colors,
            self.color_start,
            self.w,
            TETS,
            self.bulk,
            self.shear,
            self.f,
            self.nchunks,
        )
        fext = self.f_bc + self.f_point
        work, d_loc, d_dash, kin2 = _update(
            self.u,
            self.v,
            self.f,
            fext,
            mass,
            self.fixed,
            self.cn,
            self.ct,
            self.nrm,
            alpha,
            0.0,
            dt,
        )
        return s, work, d_loc, d_dash, kin2

    def compiled_step(self, emb):
        """The coupling's step in compiled code (``CompiledStep``): point forces at ``emb``'s
        points, one ``advance``, and the displacement and velocity there, the same numbers as
        those calls; None where it does not apply (static mode, more than one rank)."""
        if self.mode != "dynamic" or self.comm.size > 1:
            return None
        args = (
            self.grads,
            self.vol,
            self.u,
            self.v,
            self.zone_nodes,
            self.colors,
            self.color_start,
            self.w,
            TETS,
            float(self.bulk),
            float(self.shear),
            self.f,
            int(self.nchunks),
            self.f_bc,
            self.f_point,
            self.mass,
            self.fixed,
            self.cn,
            self.ct,
            self.nrm,
            float(self.damping),
            emb.indptr,
            emb.nodes,
            emb.weights,
        )
        books = ("_strain", "work", "_kin", "dissipated")
        return CompiledStep.booking(self, books, fused_step, args)

    def advance(self, dt, tie=None):
        """One central-difference step (dynamic mode) on rank 0. ``tie = (emb, fn)``: before
        the update, ``fn`` gets the trial velocity at this rank's embedded points (the velocity
        this step would give without it, (n, 3)) and returns point forces (n, 3) N there
        that act during this step only (the bridging multipliers)."""
        if self.mode != "dynamic":
            raise InputError(
                "FDMContinuum.advance: built with mode='static'; use solve() or mode='dynamic'."
            )
        if dt > self._dt and not self.allow_unstable:
            raise InputError(
                f"FDMContinuum.advance: dt = {dt:.4g} s exceeds the stable step {self._dt:.4g} s; "
                "use a smaller dt or build with allow_unstable_dt=True."
            )
        rank0 = self.comm.rank == 0
        if rank0:
            s = _internal_forces(
                self.grads,
                self.vol,
                self.u,
                self.zone_nodes,
                self.colors,
                self.color_start,
                self.w,
                TETS,
                self.bulk,
                self.shear,
                self.f,
                self.nchunks,
            )
        extra = None
        if tie is not None:
            emb, fn = tie
            trial = np.zeros((0, 3))
            if rank0:
                nodes = self._emb_nodes(emb)
                m = self.mass[nodes][:, None]
                rhs = m * (1.0 - dt * self.damping) * self.v[nodes] + dt * (
                    self.f[nodes] + self.f_bc[nodes] + self.f_point[nodes]
                )
                trial = self._at_points(emb, nodes, self._nodal_solve(nodes, rhs, dt))
            lam = emb.to_rows(np.asarray(fn(emb.to_points(trial)), float))
            if rank0:
                extra = emb.apply_transpose(lam, self.grid.n_nodes)
                self.f_point += extra
        if rank0:
            work, d_loc, d_dash, kin2 = _update(
                self.u,
                self.v,
                self.f,
                self.f_bc + self.f_point,
                self.mass,
                self.fixed,
                self.cn,
                self.ct,
                self.nrm,
                0.0,
                self.damping,
                dt,
            )
            self._strain, self._kin = s, 0.5 * kin2
            self.work += work
            self.dissipated += d_dash + d_loc
            if extra is not None:
                self.f_point -= extra
        self.comm.Barrier()

    def mobility(self, emb, f, dt):
        """Velocity change at this rank's embedded points (m/s, (n, 3)) that point forces f
        (N, (n, 3) there) acting for one step dt make: G (M + dt C)^-1 G^T f dt, held dofs zero."""
        f = emb.to_rows(f)
        out = np.zeros((0, 3))
        if self.comm.rank == 0:
            nodes = self._emb_nodes(emb)
            g = np.zeros((nodes.size, 3))
            scatter_nodes(emb.indptr, emb.local_index, emb.weights, f, g)
            out = self._at_points(emb, nodes, self._nodal_solve(nodes, dt * g, dt))
        return emb.to_points(out)

    def mobility_diagonal(self, emb, dt):
        """The diagonal of the mobility per point and direction (m/s per N, (n, 3), at this
        rank's points): sum over the point's nodes of N^2 dt / m (held dofs 0), a preconditioner."""
        out = np.zeros((0, 3))
        if self.comm.rank == 0:
            nodes = self._emb_nodes(emb)
            inv = np.where(
                self.mass[nodes] > 0,
                dt / np.where(self.mass[nodes] > 0, self.mass[nodes], 1.0),
                0.0,
            )
            inv = np.where(self.fixed[nodes], 0.0, inv[:, None])
            out = np.empty((emb.n_rows, 3))
            gather_nodes(
                emb.indptr, emb.local_index, emb.weights**2, np.ascontiguousarray(inv), out
            )
        return emb.to_points(out)

    @staticmethod
    def _emb_nodes(emb):
        """The embedding's distinct nodes (cached on it with each entry's index among them)."""
        if emb.unique_nodes is None:
            emb.unique_nodes, emb.local_index = np.unique(emb.nodes, return_inverse=True)
        return emb.unique_nodes

    @staticmethod
    def _at_points(emb, nodes, values):
        """G applied to values given at the embedding's distinct nodes."""
        out = np.empty((emb.n_rows, 3))
        gather_nodes(emb.indptr, emb.local_index, emb.weights, np.ascontiguousarray(values), out)
        return out

    def _nodal_solve(self, nodes, rhs, dt):
        """(m I + dt C)^-1 rhs at these nodes, as in the update (dashpots implicit, held dofs 0)."""
        if self._ns_nodes is not nodes:
            m = self.mass[nodes]
            self._ns_nodes = nodes
            # 1/m with held dofs and massless nodes 0; which nodes carry dashpots
            inv = np.where(m > 0, 1.0 / np.where(m > 0, m, 1.0), 0.0)
            self._ns_inv = np.where(self.fixed[nodes], 0.0, inv[:, None])
            self._ns_dash = np.flatnonzero((self.cn[nodes] > 0) | (self.ct[nodes] > 0))
        out = rhs * self._ns_inv
        if self._ns_dash.size:
            m = self.mass[nodes]
            dash = self._ns_dash
            k = nodes[dash]
            n = self.nrm[k]
            r = rhs[dash]
            rn = np.sum(r * n, axis=1, keepdims=True)
            out[dash] = (
                rn * n / (m[dash] + dt * self.cn[k])[:, None]
                + (r - rn * n) / (m[dash] + dt * self.ct[k])[:, None]
            )
        out[self.fixed[nodes]] = 0.0
        return out

    def relax(self, tol=1e-7, max_steps=None):
        """The static state by damped explicit stepping, in either mode: the relaxation of
        ``solve`` (density-scaled masses, FLAC's local damping). Returns a ``Solved``."""
        return self.solve(tol=tol, max_steps=max_steps)

    def solve(self, tol=None, max_steps=None):
        """Static equilibrium by damped explicit stepping (density-scaled, unit step) until the
        largest unbalanced nodal force falls below ``tol`` (None: 1e-7) times the largest
        internal one, in at most ``max_steps`` (None: 500,000). Returns a ``Solved``."""
        tol = 1e-7 if tol is None else positive("FDMContinuum.solve", "tol", tol)
        max_steps = (
            500_000
            if max_steps is None
            else int(positive("FDMContinuum.solve", "max_steps", max_steps))
        )
        steps, ratio = 0, 0.0
        if self.comm.rank == 0:
            self.v[:] = 0.0
            while steps < max_steps:
                for _ in range(CHECK_EVERY):
                    s = self._step(1.0, self.static_mass, self.alpha)[0]
                steps += CHECK_EVERY
                # FLAC's ratio: the largest unbalanced force on a free dof over the largest
                # force the zones carry (reactions included)
                free = (self.f + self.f_bc + self.f_point)[
                    ~self.fixed & (self.static_mass > 0)[:, None]
                ]
                unbal = np.abs(free).max(initial=0.0)
                ref = np.abs(self.f).max()
                ratio = unbal / ref if ref > 0 else 0.0
                # floor: the forces a roundoff of the displacements makes (a rigid motion
                # leaves no internal force to compare with)
                noise = 1e-13 * self.rows.max() * np.abs(self.u).max()
                if unbal <= max(tol * ref, noise) and (ref > 0 or noise > 0):
                    break
            else:
                raise RuntimeError(
                    f"FDMContinuum.solve: not in equilibrium after {max_steps} steps "
                    f"(unbalanced ratio {unbal / max(ref, 1e-300):.2e} > {tol})."
                )
            self.v[:] = 0.0
            self._strain = s
        steps, ratio = self.comm.bcast((steps, ratio), root=0)
        return Solved(steps, ratio, "relaxation")

    def set_fields(self, u=None, v=None):
        for field, fn in ((self.u, u), (self.v, v)):
            if fn is not None:
                field[:] = np.asarray(fn(self.grid.x.T), dtype=float).T

    def write(self, path):
        """Grid with displacement, velocity and zone weights for ParaView (rank 0): a structured
        grid (.vts) for one block, an unstructured one (.vtu) for several."""
        if self.comm.rank != 0:
            return
        self.grid.write(path, {"displacement": self.u, "velocity": self.v}, {"weight": self.w})

    _STATE = ("u", "v")
    _SUMS = ("work", "dissipated", "d_local", "_kin", "_strain")

    def state(self):
        """The fields and energy books (rank 0 holds the grid's; None on the other ranks)."""
        if self.comm.rank != 0:
            return None
        return records.make(
            "continuum.fdm",
            1,
            {
                "kind": "fdm",
                "n_nodes": self.grid.n_nodes,
                **{k: getattr(self, k).copy() for k in self._STATE},
                **{k: float(getattr(self, k)) for k in self._SUMS},
            },
        )

    def set_state(self, state):
        if self.comm.rank == 0:
            if not state or state.get("kind") != "fdm" or state["n_nodes"] != self.grid.n_nodes:
                raise InputError(
                    "FDMContinuum.set_state: the state is not from an FDM grid of "
                    f"{self.grid.n_nodes} nodes; resume on the grid the run was started on."
                )
            state = records.read(
                state,
                "continuum.fdm",
                1,
                ("kind", "n_nodes") + self._STATE + self._SUMS,
                "FDMContinuum.set_state",
            )
            for k in self._STATE:
                getattr(self, k)[:] = state[k]
            for k in self._SUMS:
                setattr(self, k, state[k])
        self.clear_point_forces()  # (the coupling sets them anew every step)
        self.comm.Barrier()

    def energy(self):
        e = {
            "kinetic": self._kin,
            "strain": self._strain,
            "work": self.work,
            "dissipated": self.dissipated,
        }
        return self.comm.bcast(e, root=0)
