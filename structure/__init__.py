"""The structure half: dolfinx elastodynamics (linear, or St Venant-Kirchhoff) on tagged gmsh
meshes (never imports numba).

    from structure import ElasticSolver, StructureConfig
    s = ElasticSolver(StructureConfig(E=12e6, nu=0.4, rho=1100.0), "gate.msh", dt=1e-4)
    nodes, facets = s.interface()
    s.write_force(F); s.advance(); u, v = s.read_displacement()
"""
from structure.config import StructureConfig  # noqa: F401


def __getattr__(name):  # dolfinx is imported only when the solver is asked for
    if name in ("ElasticSolver", "StructureWriter"):
        from structure import solver
        return getattr(solver, name)
    if name in ("MeshError", "read_mesh", "check_mesh"):
        from structure import mesh
        return getattr(mesh, name)
    raise AttributeError(name)
