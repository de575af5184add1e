"""``python -m femdem doctor``: versions of the stack and a tiny working check of each piece."""

import platform
import sys
import time
import traceback


def _check(name, fn):
    t0 = time.perf_counter()
    try:
        detail = fn()
        return True, f"  ok    {name:<10} {detail} ({time.perf_counter() - t0:.1f} s)"
    except Exception as exc:  # the point is to report every failure, not stop at the first
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return False, f"  FAIL  {name:<10} {last}"


def _numba():
    import numba
    import numpy as np
    from numba import njit, prange

    @njit(parallel=True)
    def total(a):
        s = 0.0
        for i in prange(a.size):
            s += a[i]
        return s

    a = np.arange(1000.0)
    assert total(a) == a.sum()
    return f"parallel kernel ran on the '{numba.threading_layer()}' layer"


def _gmsh():
    import gmsh

    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("doctor")
        gmsh.model.occ.addBox(0, 0, 0, 1, 1, 1)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.5)
        gmsh.model.mesh.generate(3)
        n = len(gmsh.model.mesh.getNodes()[0])
    finally:
        gmsh.finalize()
    return f"meshed a unit cube ({n} nodes)"


def dolfinx_poisson(comm, n=8):
    """Solve -lap u = 0 on the unit square with u = 1 + x + 2y on the boundary (P1 is exact);
    returns the largest nodal error over all ranks."""
    import dolfinx_solver  # noqa: F401  (sets up the PETSc/MPI libraries of the wheel)
    import numpy as np
    import ufl
    from dolfinx import fem, mesh
    from dolfinx.fem.petsc import LinearProblem

    msh = mesh.create_unit_square(comm, n, n)
    V = fem.functionspace(msh, ("Lagrange", 1))
    exact = fem.Function(V)
    exact.interpolate(lambda x: 1 + x[0] + 2 * x[1])
    msh.topology.create_connectivity(msh.topology.dim - 1, msh.topology.dim)
    facets = mesh.exterior_facet_indices(msh.topology)
    bc = fem.dirichletbc(exact, fem.locate_dofs_topological(V, msh.topology.dim - 1, facets))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    zero = fem.Constant(msh, 0.0)
    problem = LinearProblem(
        ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx,
        zero * v * ufl.dx,
        bcs=[bc],
        petsc_options={"ksp_type": "preonly", "pc_type": "lu"},
        petsc_options_prefix="femdem_doctor_",
    )
    uh = problem.solve()
    err = np.abs(uh.x.array - exact.x.array).max(initial=0.0)
    return comm.allreduce(err, op=__import__("mpi4py").MPI.MAX)


def _dolfinx(comm):
    err = dolfinx_poisson(comm)
    if err > 1e-10:
        raise RuntimeError(f"linear Poisson solution off by {err:.3g}")
    return f"P1 Poisson solve exact to {err:.1e} on {comm.size} rank(s)"


def _mpi(comm):
    total = comm.allreduce(comm.rank + 1)
    assert total == comm.size * (comm.size + 1) // 2
    return f"allreduce over {comm.size} rank(s)"


def versions():
    out = {"python": platform.python_version()}
    for mod in ("numpy", "numba", "llvmlite", "mpi4py", "gmsh", "meshio", "matplotlib", "tqdm"):
        try:
            m = __import__(mod)
            out[mod] = getattr(m, "__version__", "?")
        except Exception as exc:
            out[mod] = f"missing ({type(exc).__name__})"
    try:
        import dolfinx
        import dolfinx_solver  # noqa: F401
        from petsc4py import PETSc

        out["dolfinx"] = dolfinx.__version__
        out["petsc"] = ".".join(map(str, PETSc.Sys.getVersion()))
    except Exception as exc:
        out["dolfinx"] = f"missing ({type(exc).__name__}: {exc})"
    try:
        from mpi4py import MPI

        out["mpi"] = MPI.Get_library_version().splitlines()[0].strip()
    except Exception as exc:
        out["mpi"] = f"missing ({exc})"
    return out


def clear_cache(root=None):
    """Delete Numba's compiled-kernel cache files (.nbi index, .nbc code) under ``root``
    (default: the installed femdem package, and NUMBA_CACHE_DIR when set). Numba keys a
    cached kernel on its own file's time stamp only, so a kernel that inlines a function from
    another module keeps the old code after that module changes. Returns (files, bytes)."""
    import os

    import numba

    roots = [root] if root else [os.path.dirname(os.path.abspath(__file__))]
    if root is None and numba.config.CACHE_DIR:
        roots.append(numba.config.CACHE_DIR)
    files = size = 0
    for top in roots:
        for folder, _, names in os.walk(top):
            for name in names:
                if name.endswith((".nbi", ".nbc")):
                    path = os.path.join(folder, name)
                    size += os.path.getsize(path)
                    os.remove(path)
                    files += 1
    return files, size


def _numpy():
    from .portable import portability_warning

    said = portability_warning()
    if said:
        raise RuntimeError(said)
    return "power, exp, log, arctan2 round as the C library's (a seed makes the same rock here)"


def main(argv=None):
    """Print versions and run the checks; exit code 1 if any check failed. ``--clear-cache``
    first deletes the compiled-kernel cache (see ``clear_cache``)."""
    import numba
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    argv = sys.argv[1:] if argv is None else list(argv)
    lines = [
        f"femdem doctor: {comm.size} MPI rank(s), {numba.get_num_threads()} Numba thread(s) per "
        "rank"
    ]
    if "--clear-cache" in argv:
        files, size = clear_cache() if comm.rank == 0 else (0, 0)
        comm.Barrier()
        lines.append(
            f"  cleared {files} compiled-kernel cache files ({size / 1e6:.1f} MB); the kernels "
            "compile again on first use"
        )
    for k, v in versions().items():
        lines.append(f"  {k:<11} {v}")
    results = [
        _check("numba", _numba),
        _check("numpy", _numpy),
        _check("mpi", lambda: _mpi(comm)),
        _check("dolfinx", lambda: _dolfinx(comm)),
    ]
    if comm.rank == 0:
        results.append(_check("gmsh", _gmsh))
    ok = comm.allreduce(all(r[0] for r in results), op=MPI.LAND)
    if comm.rank == 0:
        print("\n".join(lines + [r[1] for r in results]))
        print("all checks passed" if ok else "SOME CHECKS FAILED (see FAIL lines above)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
