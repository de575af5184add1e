"""Linear elasticity on dolfinx 0.11 (P1/P2 tetrahedra), quasi-static or explicit dynamic.

Quasi-static: K assembled once and factorised (MUMPS LU, ``solver="direct"``) or
preconditioned (CG + GAMG with the six rigid-body modes as near-nullspace,
``solver="iterative"``); every later solve reuses it. Dynamic: central differences with a
lumped mass (row sums for P1; for P2, whose row sums are not all positive, the diagonal of
the consistent mass scaled to the element mass, i.e. HRZ lumping done globally) and K
applied as a matrix-vector product. Lysmer-Kuhlemeyer dashpots on ``absorbing`` boundaries.

Boundary conditions (``bcs.py``) name gmsh physical groups.
"""

import dataclasses

import dolfinx_solver  # noqa: F401  (must come before dolfinx/petsc4py: loads the wheel's PETSc/MPI)
import numpy as np
import ufl
from dolfinx import fem, geometry, la
from dolfinx.fem import petsc as fpetsc
from mpi4py import MPI
from numba import njit
from petsc4py import PETSc

from ..errors import InputError, in_range, positive
from ..io import records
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


def lame(E, nu):
    """Lame constants (lambda, mu) in Pa."""
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


@njit(cache=True)
def _central_difference(ai, aj, av, u, v, fe, mass, inv_mass, C, held, damping, dt, sums):
    """One step of ``FEMContinuum.advance`` on one rank over the assembled K (CSR ``ai``,
    ``aj``, ``av``), in place on u and v (owned dofs: all of them on one rank), with the same
    operations in the same order as the PETSc vector calls (the reference): f = fe - K u (less
    the mass-proportional damping force), v from the lumped mass (dashpots ``C`` implicit if
    ``C.size``), held dofs zero, u += dt v. ``sums`` gets [1/2 u.K u, the external work's
    increment, 1/2 v_old.M v_new, the dissipation's increment] (J)."""
    n = u.size
    dashpots = C.size > 0
    ku = np.empty(n)
    vn = np.empty(n)
    strain = 0.0
    for i in range(n):
        acc = 0.0
        for k in range(ai[i], ai[i + 1]):
            acc += av[k] * u[aj[k]]
        ku[i] = acc
        strain += u[i] * acc
    for i in range(n):
        vo = v[i]
        f = fe[i] - (ku[i] - (vo * mass[i]) * (-damping) if damping > 0 else ku[i])
        if dashpots:
            vn[i] = (vo * mass[i] + dt * f) / (mass[i] + dt * C[i])
        else:
            vn[i] = vo + dt * (f * inv_mass[i])
    for d in held:
        vn[d] = 0.0
    work = kin = diss = 0.0
    for i in range(n):
        vo = v[i]
        vm = 0.5 * (vo + vn[i])
        work += fe[i] * vm
        kin += (vo * mass[i]) * vn[i]
        if dashpots:
            diss += (vm * C[i]) * vm
        if damping > 0:
            diss -= ((vo * mass[i]) * (-damping)) * vm
        u[i] += dt * vn[i]
        v[i] = vn[i]
    sums[0] = 0.5 * strain
    sums[1] = dt * work
    sums[2] = 0.5 * kin
    sums[3] = dt * diss


@njit(cache=True)
def fused_step(args, kick, dt, u_at, v_at, acc):
    """The coupling's continuum step on one rank (``FEMContinuum.compiled_step``): the point
    loads G^T ``kick`` (N, (n_points, 3)) in place of the last ones, one central-difference
    step of ``dt`` (s), and G u, G v at the points into ``u_at``, ``v_at``; ``acc`` carries
    [1/2 u.K u, external work, kinetic energy, dissipation] (J) as the continuum books them.
    The operations and their order are those of clear_point_forces, add_point_forces,
    advance, displacement_at and velocity_at."""
    (ai, aj, av, f_ext, mass, inv_mass, C, held, sums, damping, point, u, v, u3, v3) = args[:15]
    indptr, nodes, weights = args[15], args[16], args[17]
    nodal = np.zeros((u3.shape[0], 3))
    scatter_nodes(indptr, nodes, weights, kick, nodal)
    flat = nodal.ravel()
    for i in range(point.size):
        point[i] = 0.0 + flat[i]
    n = f_ext.size
    fe = f_ext + point[:n]
    _central_difference(ai, aj, av, u, v, fe, mass, inv_mass, C, held, damping, dt, sums)
    acc[0] = sums[0]
    acc[1] += sums[1]
    acc[2] = sums[2]
    acc[3] += sums[3]
    gather_nodes(indptr, nodes, weights, u3, u_at)
    gather_nodes(indptr, nodes, weights, v3, v_at)


class FEMContinuum(Continuum):
    """Elastic continuum on a gmsh mesh read by ``dolfinx.io.gmsh`` (a MeshData).

    Parameters
    ----------
    mesh_data : dolfinx.io.gmsh.MeshData
        The mesh with its facet tags and physical groups (``meshes/``).
    E : float
        Young's modulus, Pa.
    nu : float
        Poisson ratio, -0.99 < nu < 0.5.
    rho : float, optional
        Density, kg/m^3 (default 1).
    degree : 1 or 2, optional
        Lagrange element degree (default 1).
    bcs : sequence, optional
        Boundary conditions by physical group (module doc): rollers, tractions (Pa), dashpots.
    mode : "static" or "dynamic", optional
        Solved for equilibrium, or stepped explicitly with a lumped mass (default "static").
    solver : "direct" or "iterative", optional
        The static solve (default "direct"); ``rtol`` is CG's relative tolerance.
    damping : float, optional
        Mass-proportional damping rate in dynamic mode, 1/s (dynamic relaxation; default 0).
    allow_unstable_dt : bool, optional
        Accept a step above the stable one (default False).
    compiled : bool, optional
        Dynamic mode on one rank: explicit steps in compiled code over the assembled operators
        (default True); False: PETSc's vector operations, the reference they are tested against.
    """

    def __init__(
        self,
        mesh_data,
        E,
        nu,
        rho=1.0,
        degree=1,
        bcs=(),
        mode="static",
        solver="direct",
        rtol=1e-12,
        damping=0.0,
        allow_unstable_dt=False,
        compiled=True,
    ):
        self.msh = mesh_data.mesh
        self.comm = self.msh.comm
        self.facets = mesh_data.facet_tags
        self.groups = {k: v.tag for k, v in mesh_data.physical_groups.items()}
        self.E = positive("FEMContinuum", "E", E)
        self.nu = in_range("FEMContinuum", "nu", nu, -0.99, 0.4999)
        self.rho = positive("FEMContinuum", "rho", rho)
        if degree not in (1, 2):
            raise InputError(f"FEMContinuum: 'degree' must be 1 or 2, got {degree}.")
        if mode not in ("static", "dynamic"):
            raise InputError(f"FEMContinuum: 'mode' must be 'static' or 'dynamic', got {mode!r}.")
        if solver not in ("direct", "iterative"):
            raise InputError(
                f"FEMContinuum: 'solver' must be 'direct' or 'iterative', got {solver!r}."
            )
        self.degree, self.mode, self.solver_kind = degree, mode, solver
        self.V = fem.functionspace(self.msh, ("Lagrange", degree, (3,)))
        self.W = fem.functionspace(self.msh, ("DG", 0))
        self.w = fem.Function(self.W)  # stiffness and mass weight in [0, 1]
        self.w.x.array[:] = 1.0
        self.u = fem.Function(self.V, name="displacement")
        self.v = fem.Function(self.V, name="velocity")  # dynamic: at half steps
        self.bs = 3
        imap = self.V.dofmap.index_map
        self.n_owned = imap.size_local
        self.n_nodes = imap.size_local + imap.num_ghosts
        self._parse_bcs(bcs)
        # nodal point loads (local incl. ghosts, summed on assemble)
        self._point = fem.Function(self.V)
        # numpy views of the fields' local arrays (dolfinx makes a new view at every .x.array)
        self._u_local, self._v_local, self._point_local = (
            self.u.x.array,
            self.v.x.array,
            self._point.x.array,
        )
        self.work = 0.0
        self.dissipated = 0.0
        self.rtol = positive("FEMContinuum", "rtol", rtol)
        self.damping = positive("FEMContinuum", "damping", damping, allow_zero=True)
        self.allow_unstable = bool(allow_unstable_dt)
        self._dt_stable = None
        self._strain_n = self._kin = None  # dynamic: energies at the last step's force evaluation
        self._serial = None  # one rank, dynamic: the operators as arrays for the compiled step
        self.compiled = bool(compiled) and self.comm.size == 1
        self._mob_dt = None  # the step mobility()'s cached inverse was made for
        self._mass_floor = None  # raise_mass's masses on the owned dofs, kg
        self._assemble()
        if mode == "dynamic":
            # prescribed displacements hold from the start (statics imposes them in solve())
            for bc in self.dirichlet:
                bc.set(self.u.x.array)
            self.u.x.scatter_forward()

    # ------------------------------------------------------------------ set-up
    def _facets_of(self, name):
        if name not in self.groups:
            raise InputError(
                f"FEMContinuum: the mesh has no physical group '{name}'; it has "
                f"{sorted(self.groups)}. Tag it in the gmsh script."
            )
        return self.facets.find(self.groups[name])

    def _parse_bcs(self, bcs):
        fdim = self.msh.topology.dim - 1
        self.msh.topology.create_connectivity(fdim, self.msh.topology.dim)
        self.dirichlet, self.tractions, self.absorbing = [], [], []
        self.bcs = boundary_conditions(bcs, "FEMContinuum")
        for bc in self.bcs:
            facets = self._facets_of(bc.where)
            if bc.kind == "fixed":
                dofs = fem.locate_dofs_topological(self.V, fdim, facets)
                zero = np.zeros(3, dtype=PETSc.ScalarType)
                self.dirichlet.append(fem.dirichletbc(zero, dofs, self.V))
            elif bc.kind == "roller":
                Vi = self.V.sub(bc.value)
                dofs = fem.locate_dofs_topological(Vi, fdim, facets)
                self.dirichlet.append(fem.dirichletbc(PETSc.ScalarType(0), dofs, Vi))
            elif bc.kind == "displacement":
                g = fem.Function(self.V)
                g.interpolate(bc.value)
                dofs = fem.locate_dofs_topological(self.V, fdim, facets)
                self.dirichlet.append(fem.dirichletbc(g, dofs))
            elif bc.kind == "traction":
                self.tractions.append((self.groups[bc.where], bc))
            else:
                self.absorbing.append(self.groups[bc.where])

    def _sigma(self, u):
        lam, mu = lame(self.E, self.nu)
        eps = ufl.sym(ufl.grad(u))
        return lam * ufl.tr(eps) * ufl.Identity(3) + 2 * mu * eps

    def _assemble(self):
        V = self.V
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        dx = ufl.Measure("dx", domain=self.msh)
        ds = ufl.Measure("ds", domain=self.msh, subdomain_data=self.facets)
        n = ufl.FacetNormal(self.msh)
        self.a_form = fem.form(self.w * ufl.inner(self._sigma(u), ufl.sym(ufl.grad(v))) * dx)
        L = ufl.inner(fem.Constant(self.msh, np.zeros(3)), v) * dx
        for tag, bc in self.tractions:
            if bc.is_pressure:
                L += -bc.value * ufl.inner(n, v) * ds(tag)
            else:
                L += ufl.inner(fem.Constant(self.msh, bc.value), v) * ds(tag)
        self.L_form = fem.form(L)
        bcs = self.dirichlet + self._inactive_bcs()
        self._serial = None
        self.f_ext = fpetsc.assemble_vector(self.L_form)
        self.f_ext.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        if self.mode == "static":
            self.K = fpetsc.assemble_matrix(self.a_form, bcs=bcs)
            self.K.assemble()
            self._make_solver()
        else:
            self.K = fpetsc.assemble_matrix(self.a_form)
            self.K.assemble()
            self._lump_mass()
            self._assemble_dashpots()
            self._dirichlet_dofs = self._held_dofs()

    def _inactive_bcs(self):
        """Nodes whose every cell has w = 0 (the cavity where the DEM lives) are held at zero,
        as the FDM back-end switches such zones off; their mass is set to one below so the
        explicit update stays defined. The test counts cells on every rank (ghost nodes)."""
        touched = fem.Function(self.V)
        on = np.flatnonzero(self.w.x.array > 0)
        touched.x.array.reshape(-1, 3)[np.unique(self.V.dofmap.list[on]), 0] = 1.0
        touched.x.scatter_reverse(la.InsertMode.add)
        touched.x.scatter_forward()
        idle = np.flatnonzero(touched.x.array.reshape(-1, 3)[:, 0] == 0).astype(np.int32)
        self.n_inactive = self.comm.allreduce(int(np.sum(idle < self.n_owned)))
        self._inactive = (
            [fem.dirichletbc(np.zeros(3, dtype=PETSc.ScalarType), idle, self.V)]
            if self.n_inactive
            else []
        )
        self._idle_nodes = idle
        return self._inactive

    def _make_solver(self):
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOperators(self.K)
        ksp.setOptionsPrefix(f"femdem_fem_{id(self)}_")
        if self.solver_kind == "direct":
            ksp.setType("preonly")
            pc = ksp.getPC()
            pc.setType("lu")
            pc.setFactorSolverType("mumps")
        else:
            self.K.setNearNullSpace(self._rigid_body_modes())
            ksp.setType("cg")
            ksp.getPC().setType("gamg")
            ksp.setTolerances(rtol=self.rtol, atol=1e-300, max_it=5000)
        ksp.setFromOptions()
        self.ksp = ksp

    def _rigid_body_modes(self):
        """The six rigid-body displacement fields of the space, as a PETSc near-nullspace."""
        x = self.V.tabulate_dof_coordinates()[: self.n_owned]
        vecs = []
        for k in range(6):
            f = fem.Function(self.V)
            a = f.x.array.reshape(-1, 3)[: self.n_owned]
            if k < 3:
                a[:, k] = 1.0
            else:
                i, j = [(0, 1), (1, 2), (2, 0)][k - 3]
                a[:, i] = -x[:, j]
                a[:, j] = x[:, i]
            f.x.scatter_forward()
            vecs.append(f.x.petsc_vec.copy())  # copy now: the Function's memory goes with it
        basis = vecs
        # Gram-Schmidt, so that GAMG gets an orthonormal basis
        for i, b in enumerate(basis):
            for c in basis[:i]:
                b.axpy(-b.dot(c), c)
            b.normalize()
        return PETSc.NullSpace().create(vectors=basis, comm=self.comm)

    def _lump_mass(self):
        self._mob_dt = None  # the mobility's cached inverse masses are stale now
        self._serial = None
        v = ufl.TestFunction(self.V)
        dx = ufl.Measure("dx", domain=self.msh)
        if self.degree == 1:
            m = fpetsc.assemble_vector(
                fem.form(self.rho * self.w * ufl.inner(fem.Constant(self.msh, np.ones(3)), v) * dx)
            )
        else:
            u = ufl.TrialFunction(self.V)
            M = fpetsc.assemble_matrix(fem.form(self.rho * self.w * ufl.inner(u, v) * dx))
            M.assemble()
            m = M.getDiagonal()
            total = fpetsc.assemble_vector(
                fem.form(self.rho * self.w * ufl.inner(fem.Constant(self.msh, np.ones(3)), v) * dx)
            )
            total.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            m.scale(total.sum() / m.sum())
        m.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        idle = self._idle_nodes[self._idle_nodes < self.n_owned]
        if idle.size:
            arr = m.array.copy().reshape(-1, 3)
            arr[idle] = 1.0  # held at zero; any positive value will do
            m.array[:] = arr.ravel()
        if self._mass_floor is not None:  # raise_mass's floor outlives a new assembly
            m.array[:] = np.maximum(m.array, self._mass_floor)
        self.mass = m
        if m.min()[1] <= 0:
            raise InputError(
                "FEMContinuum: a lumped nodal mass is not positive; check 'rho' and the weight "
                "w(x) (use a floor w_min > 0 in dynamic mode)."
            )
        self.inv_mass = m.copy()
        self.inv_mass.reciprocal()

    def _assemble_dashpots(self):
        self.C = None
        if not self.absorbing:
            return
        lam, mu = lame(self.E, self.nu)
        cp = np.sqrt((lam + 2 * mu) / self.rho)
        cs = np.sqrt(mu / self.rho)
        u, v = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        n = ufl.FacetNormal(self.msh)
        ds = ufl.Measure("ds", domain=self.msh, subdomain_data=self.facets)
        un = ufl.inner(u, n) * n
        form = 0
        for tag in self.absorbing:
            form += (
                self.rho * self.w * (cp * ufl.inner(un, v) + cs * ufl.inner(u - un, v)) * ds(tag)
            )
        # lumped (row sums), so the explicit update stays diagonal
        C = fpetsc.assemble_matrix(fem.form(form))
        C.assemble()
        ones = C.createVecRight()
        ones.set(1.0)
        self.C = C.createVecLeft()
        C.mult(ones, self.C)

    # ------------------------------------------------------------------ coefficient field
    def set_weight(self, w):
        """Scale stiffness and mass by w(x) in [0, 1] (callable on (3, n) cell midpoints, or a
        constant). Reassembles the operators."""
        before = self.w.x.array.copy()
        if callable(w):
            self.w.interpolate(w)
        else:
            self.w.x.array[:] = float(w)
        lo = self.comm.allreduce(self.w.x.array.min(initial=np.inf), op=MPI.MIN)
        hi = self.comm.allreduce(self.w.x.array.max(initial=-np.inf), op=MPI.MAX)
        if not (0.0 <= lo and hi <= 1.0):
            self.w.x.array[:] = before  # refused: the weights stay as they were
            raise InputError(
                f"FEMContinuum.set_weight: w must lie in [0, 1], got {lo:g} to {hi:g}."
            )
        self._dt_stable = None
        self._assemble()

    # ------------------------------------------------------------------ points
    def locate(self, points, previous=None, pad=0.0):
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        if previous is not None and self.comm.allreduce(
            previous.n_points == pts.shape[0], op=MPI.LAND
        ):
            emb = self._embed(previous.route, previous.to_rows(pts), previous.cells)
            inside = (
                bool(np.all(emb.weights >= -1e-10))
                if self.degree == 1
                else bool(
                    np.all(emb.reference.min(axis=1, initial=0.0) >= -1e-10)
                    and np.all(emb.reference.sum(axis=1) <= 1 + 1e-10)
                )
            )
            if self.comm.allreduce(inside, op=MPI.LAND):
                emb.reused = True
                return emb
        # each rank asks for its own points; dolfinx finds the one rank that owns each
        owner = np.full(pts.shape[0], -1, np.int64)
        search = np.zeros(pts.shape[0], np.int64)  # which search found each point
        found = [self._owners(pts, np.arange(pts.shape[0]), 1e-10, owner)]
        if self.comm.allreduce(bool(np.any(owner < 0)) and pad > 0, op=MPI.LOR):
            # a second, padded search for the points just outside only (a padded search may
            # hand a point inside one cell to its neighbour)
            missing = np.flatnonzero(owner < 0)
            found.append(self._owners(pts, missing, float(pad), owner))
            search[missing] = 1
        error = outside_error(self.comm, pts, np.flatnonzero(owner < 0))
        if error is not None:
            raise error
        route = Route(self.comm, owner)
        rows = route.forward(np.c_[pts, search], width=4)
        # dolfinx hands each owner its points grouped by asking rank, in the asker's order,
        # search by search: give each routed row its cell from the search that found it
        cells = np.empty(route.n_rows, np.int32)
        for k, (src, got, got_cells) in enumerate(found):
            mine = np.flatnonzero(rows[:, 3] == k)
            order = np.argsort(src, kind="stable")
            if (
                order.size != mine.size
                or not np.array_equal(route.source[mine], src[order])
                or not np.allclose(
                    got[order],
                    rows[mine, :3],
                    rtol=0,
                    atol=1e-12 * (1 + np.abs(got).max(initial=0)),
                )
            ):
                raise RuntimeError("locate: dolfinx returned owned points in an unexpected order")
            cells[mine] = got_cells[order]
        return self._embed(route, rows[:, :3], cells)

    def _owners(self, pts, which, padding, owner):
        """One search (collective) for this rank's points ``pts[which]``: their owning ranks
        go into ``owner`` (-1: none); returns, for the points this rank owns, their asking
        ranks, coordinates and cells."""
        data = geometry.determine_point_ownership(
            self.msh, np.ascontiguousarray(pts[which]), padding
        )
        owner[which] = np.asarray(data.src_owner)
        return (
            np.asarray(data.dest_owner, np.int64),
            np.asarray(data.dest_points).reshape(-1, 3),
            np.asarray(data.dest_cells, np.int32),
        )

    def _embed(self, route, pts, cells):
        """The embedding of the rows ``pts`` (this rank's, in ``cells``) reached by ``route``."""
        cmap = self.msh.geometry.cmaps[0]
        gx = self.msh.geometry.x
        gdofs = self.msh.geometry.dofmaps[0]
        elem = self.V.element.basix_element
        dofmap = self.V.dofmap.list
        nd = dofmap.shape[1]
        n = pts.shape[0]
        nodes = np.empty(n * nd, np.int32)
        weights = np.empty(n * nd)
        ref = np.empty((n, 3))
        for r, (p, c) in enumerate(zip(pts, cells)):
            X = cmap.pull_back(p.reshape(1, 3), gx[gdofs[c]])
            ref[r] = X[0]
            phi = elem.tabulate(0, X)[0, 0, :, 0]
            nodes[r * nd : (r + 1) * nd] = dofmap[c]
            weights[r * nd : (r + 1) * nd] = phi
        indptr = np.arange(n + 1, dtype=np.int64) * nd
        return Embedding(route, indptr, nodes, weights, np.asarray(cells, np.int32), reference=ref)

    def displacement_at(self, emb):
        return emb.to_points(emb.apply(self._u_local.reshape(-1, 3)))

    def velocity_at(self, emb):
        return emb.to_points(emb.apply(self._v_local.reshape(-1, 3)))

    def add_point_forces(self, emb, f):
        nodal = emb.apply_transpose(emb.to_rows(f), self.n_nodes)
        self._point_local[:] += nodal.ravel()

    def clear_point_forces(self):
        self._point_local[:] = 0.0

    def _point_vec(self):
        """Point loads as an owned-dof PETSc vector (ghost contributions summed to owners)."""
        return self._owned_sum(self._point.x.array)

    def _owned_sum(self, local):
        """An owned-dof PETSc vector from nodal values on this rank's dofs, ghosts included:
        the ghost entries hold contributions for other ranks and are summed to their owners."""
        tmp = fem.Function(self.V)
        tmp.x.array[:] = local
        tmp.x.scatter_reverse(la.InsertMode.add)
        vec = self.v.x.petsc_vec.duplicate()
        vec.array[:] = tmp.x.array[: vec.getLocalSize()]
        return vec

    # ------------------------------------------------------------------ solving
    def solve(self, tol=None, max_steps=None):
        """Equilibrium displacement for tractions, point loads and Dirichlet data. ``tol`` and
        ``max_steps``: CG's relative tolerance and iteration limit for this solve (None: the
        ``rtol`` built with, PETSc's limit); a direct solve uses neither. Returns a ``Solved``."""
        if self.mode != "static":
            raise InputError(
                "FEMContinuum.solve: built with mode='dynamic'; use advance(dt) or mode='static'."
            )
        if self.solver_kind == "iterative":
            rtol = positive("FEMContinuum.solve", "tol", tol) if tol is not None else self.rtol
            its = (
                int(positive("FEMContinuum.solve", "max_steps", max_steps))
                if max_steps is not None
                else PETSc.DEFAULT
            )
            self.ksp.setTolerances(rtol=rtol, atol=0.0, max_it=its)
        b = self.f_ext.copy()
        b.axpy(1.0, self._point_vec())
        bcs = self.dirichlet + self._inactive
        fpetsc.apply_lifting(b, [self.a_form], bcs=[bcs])
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fpetsc.set_bc(b, bcs)
        x = self.u.x.petsc_vec
        self.ksp.solve(b, x)
        if self.ksp.getConvergedReason() < 0:
            raise RuntimeError(
                "FEMContinuum.solve: the linear solver failed (reason "
                f"{self.ksp.getConvergedReason()})."
            )
        self.u.x.scatter_forward()
        # FLAC's ratio on the free dofs: |b - K u| against |K u| (b holds the lifted
        # prescribed displacements, so K u is the internal force a displacement load makes)
        ku = b.duplicate()
        self.K.mult(x, ku)
        free = np.ones(ku.getLocalSize(), bool)
        held = self._held_dofs()
        free[held[held < free.size]] = False
        unbal = self.comm.allreduce(np.abs(b.array - ku.array)[free].max(initial=0.0), op=MPI.MAX)
        ref = self.comm.allreduce(np.abs(ku.array)[free].max(initial=0.0), op=MPI.MAX)
        iterative = self.solver_kind == "iterative"
        return Solved(
            self.ksp.getIterationNumber() if iterative else 0,
            unbal / ref if ref > 0 else 0.0,
            "cg" if iterative else "lu",
        )

    def _held_dofs(self):
        """Local indices of the dofs that Dirichlet conditions (and switched-off cells) hold."""
        bcs = self.dirichlet + self._inactive
        return (
            np.unique(np.concatenate([bc.dof_indices()[0] for bc in bcs]))
            if bcs
            else np.zeros(0, np.int32)
        )

    def stable_dt(self):
        """2 / sqrt(lambda_max(M^-1 K)), lambda_max bounded from above by Gershgorin's theorem
        on the rows of M^-1 K (so the step is guaranteed stable), s."""
        ai, aj, av = self.K.getValuesCSR()
        rows = np.add.reduceat(np.abs(av), ai[:-1]) if av.size else np.zeros(0)
        rows[np.diff(ai) == 0] = 0.0
        lam = np.max(rows * self.inv_mass.array, initial=0.0)
        lam = self.comm.allreduce(lam, op=MPI.MAX)
        return 2.0 / np.sqrt(lam)

    def advance(self, dt, tie=None):
        """One central-difference step: v(t+dt/2) = v(t-dt/2) + dt M^-1 (f_ext + f_point - K u - C
        v), u += dt v. ``tie = (emb, fn)``: before the update, ``fn`` gets the trial velocity at the
        embedded points (what this step gives without it, (n, 3) at this rank's points) and returns
        point forces (n, 3) N acting during this step only (the bridging multipliers)."""
        if self.mode != "dynamic":
            raise InputError(
                "FEMContinuum.advance: built with mode='static'; use solve() or mode='dynamic'."
            )
        if self._dt_stable is None:
            self._dt_stable = self.stable_dt()
        if dt > self._dt_stable and not self.allow_unstable:
            raise InputError(
                f"FEMContinuum.advance: dt = {dt:.4g} s exceeds the stable step "
                f"{self._dt_stable:.4g} s; "
                "use a smaller dt or build with allow_unstable_dt=True."
            )
        if tie is None and self.compiled:
            return self._advance_serial(dt)
        u, v = self.u.x.petsc_vec, self.v.x.petsc_vec
        fe = self.f_ext.copy()
        fe.axpy(1.0, self._point_vec())
        ku = fe.duplicate()
        self.K.mult(u, ku)
        self._strain_n = 0.5 * u.dot(ku)  # at the time the forces are evaluated
        vold = v.copy()
        fdamp = None
        if self.damping > 0:
            fdamp = vold.copy()
            fdamp.pointwiseMult(fdamp, self.mass)
            # explicit on the old velocity: linear, so the tie stays exact
            fdamp.scale(-self.damping)
            ku.axpy(-1.0, fdamp)  # carried with the internal force (not external work)
        if tie is not None:
            emb, fn = tie
            f = fe.copy()
            f.axpy(-1.0, ku)
            trial = fem.Function(self.V)
            trial.x.petsc_vec.array[:] = self._velocity_update(vold, f, dt).array
            trial.x.scatter_forward()
            lam = np.asarray(fn(emb.to_points(emb.apply(trial.x.array.reshape(-1, 3)))), float)
            fe.axpy(1.0, self._nodal_vec(emb, lam))
        f = fe.copy()
        f.axpy(-1.0, ku)
        v.array[:] = self._velocity_update(vold, f, dt).array
        vm = vold.copy()
        vm.axpy(1.0, v)
        vm.scale(0.5)
        self.work += dt * fe.dot(vm)
        mv = vold.copy()
        mv.pointwiseMult(mv, self.mass)
        self._kin = 0.5 * mv.dot(v)
        if self.C is not None:
            cv = vm.copy()
            cv.pointwiseMult(cv, self.C)
            self.dissipated += dt * cv.dot(vm)
        if fdamp is not None:
            self.dissipated -= dt * fdamp.dot(vm)
        u.axpy(dt, v)
        self.u.x.scatter_forward()
        self.v.x.scatter_forward()

    def _serial_arrays(self):
        """K's CSR arrays, the loads, masses, dashpots and held dofs for the compiled step (made
        once per assembly: the PETSc calls cost more than the arithmetic on a far field of a few
        thousand dofs), and its sums' buffer."""
        if self._serial is None:
            ai, aj, av = self.K.getValuesCSR()
            C = self.C.array.copy() if self.C is not None else np.zeros(0)
            held = np.asarray(self._dirichlet_dofs, np.int64)
            self._serial = (
                ai.astype(np.int64),
                aj.astype(np.int64),
                av.copy(),
                self.f_ext.array.copy(),
                self.mass.array.copy(),
                self.inv_mass.array.copy(),
                C,
                held,
                np.zeros(4),
            )
        return self._serial

    def _advance_serial(self, dt):
        """``advance`` without a tie on one rank: the compiled step over K's arrays."""
        ai, aj, av, f_ext, mass, inv_mass, C, held, sums = self._serial_arrays()
        n = f_ext.size
        fe = f_ext + self._point_local[:n]
        _central_difference(
            ai,
            aj,
            av,
            self._u_local[:n],
            self._v_local[:n],
            fe,
            mass,
            inv_mass,
            C,
            held,
            float(self.damping),
            float(dt),
            sums,
        )
        self._strain_n = float(sums[0])
        self.work += float(sums[1])
        self._kin = float(sums[2])
        self.dissipated += float(sums[3])

    def compiled_step(self, emb):
        """The coupling's step in compiled code (``CompiledStep``): point forces at ``emb``'s
        points, one ``advance``, and the displacement and velocity there, the same numbers as
        those calls; None where it does not apply (static mode, the PETSc reference, more than
        one rank)."""
        if self.mode != "dynamic" or not self.compiled or self.comm.size > 1:
            return None
        ai, aj, av, f_ext, mass, inv_mass, C, held, sums = self._serial_arrays()
        n = f_ext.size
        args = (
            ai,
            aj,
            av,
            f_ext,
            mass,
            inv_mass,
            C,
            held,
            sums,
            float(self.damping),
            self._point_local,
            self._u_local[:n],
            self._v_local[:n],
            self._u_local.reshape(-1, 3),
            self._v_local.reshape(-1, 3),
            emb.indptr,
            emb.nodes,
            emb.weights,
        )
        books = ("_strain_n", "work", "_kin", "dissipated")
        return CompiledStep.booking(self, books, fused_step, args)

    def _velocity_update(self, vold, f, dt):
        """The new half-step velocity (owned dofs) from the old one and the force f: diagonal
        M, dashpots implicit, Dirichlet dofs zero."""
        if self.C is not None:
            # dashpot on the half-step velocity, implicit in the diagonal: unconditionally stable
            v = vold.copy()
            v.pointwiseMult(v, self.mass)
            v.axpy(dt, f)
            denom = self.mass.copy()
            denom.axpy(dt, self.C)
            v.pointwiseDivide(v, denom)
        else:
            v = f.copy()
            v.pointwiseMult(v, self.inv_mass)
            v.aypx(dt, vold)
        if self._dirichlet_dofs.size:
            arr = v.array
            arr[self._dirichlet_dofs[self._dirichlet_dofs < arr.size]] = 0.0
        return v

    def raise_mass(self, emb, k, omega):
        omega = positive("FEMContinuum.raise_mass", "omega", omega)
        if self.mode != "dynamic":
            raise InputError(
                "FEMContinuum.raise_mass: a lumped mass exists in mode='dynamic' only."
            )
        f = np.repeat(np.asarray(k, float).reshape(-1, 1), 3, axis=1)
        kappa = self._nodal_vec(emb, f).array  # owned dofs, each node's three alike
        m = self.mass.array.copy()
        free = kappa > 0
        free[self._dirichlet_dofs[self._dirichlet_dofs < free.size]] = False
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            need = kappa / omega**2
        if not self.comm.allreduce(bool(np.all(np.isfinite(need))), op=MPI.LAND):
            raise InputError(
                f"FEMContinuum.raise_mass: 'omega' = {omega:g} 1/s makes the nodal masses "
                "overflow; cap the frequency near the continuum's own (2 / stable_dt())."
            )
        up = free & (need > m)
        # the three dofs of a node count once in the masses reported
        loaded = self.comm.allreduce(float(m[free].sum()) / 3.0)
        added = self.comm.allreduce(float((need[up] - m[up]).sum()) / 3.0)
        floor = np.zeros_like(m) if self._mass_floor is None else self._mass_floor
        floor[up] = need[up]
        self._mass_floor = floor
        m[up] = need[up]
        self.mass.array[:] = m
        self.inv_mass = self.mass.copy()
        self.inv_mass.reciprocal()
        self._mob_dt = None
        self._serial = None
        self._dt_stable = None
        return added, loaded

    def _nodal_vec(self, emb, f):
        """G^T f as an owned-dof PETSc vector (f: (n, 3) at this rank's embedded points)."""
        return self._owned_sum(emb.apply_transpose(emb.to_rows(f), self.n_nodes).ravel())

    def mobility_diagonal(self, emb, dt):
        """The diagonal of the mobility per point and direction (m/s per N, (n, 3), at this
        rank's points): sum over the point's nodes of N^2 dt / m (Dirichlet dofs 0), a
        preconditioner."""
        inv = fem.Function(self.V)
        inv.x.petsc_vec.array[:] = dt * self.inv_mass.array
        if self._dirichlet_dofs.size:
            arr = inv.x.petsc_vec.array
            arr[self._dirichlet_dofs[self._dirichlet_dofs < arr.size]] = 0.0
        inv.x.scatter_forward()
        squared = dataclasses.replace(emb, weights=emb.weights**2)
        return emb.to_points(squared.apply(inv.x.array.reshape(-1, 3)))

    def mobility(self, emb, f, dt):
        """Velocity change at this rank's embedded points (m/s, (n, 3)) that point forces
        f (N, (n, 3)) acting for one step dt make: G (M + dt C)^-1 G^T f dt, Dirichlet dofs zero."""
        if self._mob_dt != dt:
            # dt (M + dt C)^-1 on the owned dofs, held dofs 0, and a work vector (the CG of the
            # bridging tie calls this every iteration)
            m = self.mass.array.copy()
            if self.C is not None:
                m += dt * self.C.array
            inv = dt / m
            inv[self._dirichlet_dofs[self._dirichlet_dofs < inv.size]] = 0.0
            self._mob_dt, self._mob_inv, self._mob_work = dt, inv, fem.Function(self.V)
        w = self._mob_work
        w.x.array[:] = emb.apply_transpose(emb.to_rows(f), self.n_nodes).ravel()
        w.x.scatter_reverse(la.InsertMode.add)
        n = self._mob_inv.size
        w.x.array[:n] *= self._mob_inv
        w.x.scatter_forward()
        return emb.to_points(emb.apply(w.x.array.reshape(-1, 3)))

    def relax(self, tol=1e-7, max_steps=None, alpha=0.8):
        """Static state by explicit stepping with FLAC's local damping (dynamic mode only):
        steps at 0.9 of the stable step (over sqrt(1 + alpha)) until the largest unbalanced force on
        a free dof is below ``tol`` times the largest internal one, in at most ``max_steps`` (None:
        200,000). Returns a ``Solved``."""
        if self.mode != "dynamic":
            raise InputError(
                "FEMContinuum.relax: needs mode='dynamic' (it steps the explicit scheme)."
            )
        dt = 0.9 * self.stable_dt() / np.sqrt(1.0 + alpha)  # local damping stiffens the update
        u, v = self.u.x.petsc_vec, self.v.x.petsc_vec
        fe = self.f_ext.copy()
        fe.axpy(1.0, self._point_vec())
        ku = fe.duplicate()
        free = np.ones(v.getLocalSize(), bool)
        free[self._dirichlet_dofs[self._dirichlet_dofs < free.size]] = False
        max_steps = (
            200_000
            if max_steps is None
            else int(positive("FEMContinuum.relax", "max_steps", max_steps))
        )
        steps = 0
        while steps < max_steps:
            for _ in range(CHECK_EVERY):
                self.K.mult(u, ku)
                f = fe.array - ku.array
                va = v.array
                fd = -alpha * np.abs(f) * np.sign(va)
                va += dt * (f + fd) * self.inv_mass.array
                va[~free] = 0.0
                u.axpy(dt, v)
            steps += CHECK_EVERY
            unbal = self.comm.allreduce(np.abs(f[free]).max(initial=0.0), op=MPI.MAX)
            ref = self.comm.allreduce(np.abs(ku.array).max(initial=0.0), op=MPI.MAX)
            if ref > 0 and unbal <= tol * ref:
                break
        else:
            raise RuntimeError(f"FEMContinuum.relax: not in equilibrium after {max_steps} steps.")
        v.set(0.0)
        self.u.x.scatter_forward()
        self.v.x.scatter_forward()
        return Solved(steps, unbal / ref, "relaxation")

    def energy(self):
        """Kinetic, strain 1/2 u.K u (K assembled with the weight w), external work, dashpot
        dissipation (J)."""
        if self.mode == "dynamic" and self._strain_n is not None:
            strain = self._strain_n
        else:
            u = self.u.x.petsc_vec
            ku = u.duplicate()
            self.K.mult(u, ku)
            strain = 0.5 * u.dot(ku)
        # dynamic: both at the time t of the last force evaluation, the kinetic energy as
        # 1/2 v(t-dt/2).M v(t+dt/2): their sum is what central differences conserve exactly
        # for a linear undamped system
        kin = self._kin if self._kin is not None else 0.0
        return {"kinetic": kin, "strain": strain, "work": self.work, "dissipated": self.dissipated}

    def _node_keys(self):
        """Integer keys of this rank's dof nodes (owned then ghosts) from their coordinates,
        the same on any partition of the same mesh."""
        X = self.V.tabulate_dof_coordinates()[: self.n_nodes]
        lo = X.min(axis=0) if X.size else np.full(3, np.inf)
        hi = X.max(axis=0) if X.size else np.full(3, -np.inf)
        self.comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
        self.comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
        return np.rint((X - lo) / (1e-9 * max(float(np.max(hi - lo)), 1e-300))).astype(np.int64)

    _SUMS = ("work", "dissipated", "_strain_n", "_kin")

    def state(self):
        """Displacement and velocity by node (keyed by position, so any partition reads them
        back) and the energy books, gathered on rank 0 (None elsewhere)."""
        keys = self._node_keys()[: self.n_owned]
        u = self.u.x.array.reshape(-1, 3)[: self.n_owned]
        v = self.v.x.array.reshape(-1, 3)[: self.n_owned]
        parts = self.comm.gather((keys, u.copy(), v.copy()), root=0)
        if self.comm.rank != 0:
            return None
        sums = {k: float(getattr(self, k)) for k in self._SUMS if getattr(self, k) is not None}
        return records.make(
            "continuum.fem",
            1,
            {
                "kind": "fem",
                "degree": self.degree,
                "keys": np.concatenate([p[0] for p in parts]),
                "u": np.concatenate([p[1] for p in parts]),
                "v": np.concatenate([p[2] for p in parts]),
                **sums,
            },
        )

    def set_state(self, state):
        state = self.comm.bcast(state if self.comm.rank == 0 else None, root=0)
        n_global = self.comm.allreduce(self.n_owned)
        if (
            not state
            or state.get("kind") != "fem"
            or state["degree"] != self.degree
            or len(state["keys"]) != n_global
        ):
            raise InputError(
                f"FEMContinuum.set_state: the state is not from a degree-{self.degree} field on "
                "this "
                f"mesh ({n_global} nodes); resume on the mesh and degree the run was started on."
            )
        state = records.read(state, "continuum.fem", 1, where="FEMContinuum.set_state")
        where = {tuple(k): i for i, k in enumerate(state["keys"])}
        rows = np.array([where.get(tuple(k), -1) for k in self._node_keys()], np.int64)
        if self.comm.allreduce(int(np.sum(rows < 0))):
            raise InputError(
                "FEMContinuum.set_state: nodes of this mesh are not in the state; resume on the "
                "mesh the run was started on."
            )
        for f, name in ((self.u, "u"), (self.v, "v")):
            f.x.array.reshape(-1, 3)[: self.n_nodes] = state[name][rows]
            f.x.scatter_forward()
        for k in self._SUMS:
            if k in state:
                setattr(self, k, state[k])
        self.clear_point_forces()  # (the coupling sets them anew every step)

    def set_fields(self, u=None, v=None):
        for field, fn in ((self.u, u), (self.v, v)):
            if fn is not None:
                field.interpolate(fn)
                field.x.scatter_forward()

    def write(self, path):
        """Displacement (interpolated to P1 if P2) to an XDMF file for ParaView."""
        from dolfinx.io import XDMFFile

        out = self.u
        if self.degree != 1:
            V1 = fem.functionspace(self.msh, ("Lagrange", 1, (3,)))
            out = fem.Function(V1, name="displacement")
            out.interpolate(self.u)
        with XDMFFile(self.comm, path, "w") as f:
            f.write_mesh(self.msh)
            f.write_function(out)
