"""The structure solver against beam theory, energy, generalized-alpha, MPI.

One coarse mesh for all: a cantilever L = 1 m, t = 0.05 m (L/t = 20), 2 P2 triangles through
the thickness (h = 0.025 m, 810 dofs), steel. Every test reuses the same compiled forms.
"""
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from meshes import beam
from structure.config import StructureConfig, time_parameters
from structure.solver import ElasticSolver
from workflows.config import ConfigError

L, T_, E, NU, RHO, P = 1.0, 0.05, 2.0e11, 0.3, 7800.0, 1000.0
I = T_ ** 3 / 12


def f1_ref(E_eff):
    return 1.8751040687 ** 2 / (2 * math.pi) * math.sqrt(E_eff * I / (RHO * T_ * L ** 4))


@pytest.fixture(scope="module")
def mesh(tmp_path_factory):
    return beam.build(tmp_path_factory.mktemp("beam") / "beam.msh", size=0.025, length=L, thickness=T_)


def tip_load(solver):
    def traction(x, t):
        tr = np.zeros((solver.gdim, x.shape[1]))
        tr[1] = -P / T_
        return tr
    solver.set_traction(traction)


def make(mesh, dt=1e-3, **kw):
    return ElasticSolver(StructureConfig(**{"E": E, "nu": NU, "rho": RHO, "plane": "stress", **kw}), mesh, dt=dt)


@pytest.mark.parametrize("plane", ["stress", "strain"])
def test_static_tip_deflection(mesh, plane):
    s = make(mesh, plane=plane)
    tip_load(s)
    s.solve_static()
    E_eff = E if plane == "stress" else E / (1 - NU ** 2)
    ref = P * L ** 3 / (3 * E_eff * I)
    d = -s.point_displacement([[L, 0.0]])[0, 1]
    assert d == pytest.approx(ref, rel=0.01)
    # work of the slowly applied load = strain energy
    assert s.energies()["strain"] == pytest.approx(0.5 * P * d, rel=0.01)


def test_interface_arrays_and_nodal_forces(mesh):
    s = make(mesh)
    nodes, facets = s.interface()
    assert nodes.shape == (5, 2) and facets.shape == (2, 3)         # 2 P2 lines on the tip
    assert np.allclose(nodes[:, 0], L)
    # [end0, end1, mid]: the mid node is the mean of the ends; outward normal (t_y, -t_x) = +x
    assert np.allclose(nodes[facets[:, 2]], 0.5 * (nodes[facets[:, 0]] + nodes[facets[:, 1]]))
    tvec = nodes[facets[:, 1]] - nodes[facets[:, 0]]
    assert np.all(tvec[:, 1] > 0)
    assert s.interface_measure() == pytest.approx(T_, rel=1e-12)
    # nodal forces summing to the resultant -P: consistent P2 weights (1/6, 2/3, 1/6 per edge)
    w = np.zeros(len(nodes))
    for f in facets:
        le = np.linalg.norm(nodes[f[1]] - nodes[f[0]])
        w[f] += le * np.array([1 / 6, 1 / 6, 2 / 3])
    F = np.zeros_like(nodes)
    F[:, 1] = -P * w / w.sum()
    assert F[:, 1].sum() == pytest.approx(-P, rel=1e-14)
    s.write_force(F)
    s.solve_static()
    u, v = s.read_displacement()
    d = -s.point_displacement([[L, 0.0]])[0, 1]
    assert d == pytest.approx(P * L ** 3 / (3 * E * I), rel=0.01)
    assert s.work == pytest.approx(0.5 * np.sum(F * u), rel=1e-12)   # W = 1/2 F.u, each node once
    with pytest.raises(ValueError, match="shape"):
        s.write_force(F[:-1])


def _release(s):
    tip_load(s)
    s.solve_static()
    s.set_traction(None)
    s.equilibrate()


def test_free_vibration_frequency_and_energy(mesh):
    """Newmark average acceleration: f1 within 1 % of Euler-Bernoulli, total energy constant
    within 0.1 % over 10 periods."""
    f_ref = f1_ref(E)
    nper = 40
    s = make(mesh, dt=1.0 / f_ref / nper)
    _release(s)
    E0 = s.energies()["strain"]
    tot0 = s.energies()["total"]
    ts, uy, drift = [0.0], [s.point_displacement([[L, 0]])[0, 1]], 0.0
    for _ in range(10 * nper):
        s.advance()
        ts.append(s.t)
        uy.append(s.point_displacement([[L, 0]])[0, 1])
        drift = max(drift, abs(s.energies()["total"] - tot0) / E0)
    from workflows.cantilever import period_from_crossings
    f = 1.0 / period_from_crossings(np.array(ts), np.array(uy))
    assert f == pytest.approx(f_ref, rel=0.01)
    assert drift < 1e-3
    assert s.step == 10 * nper and s.t == pytest.approx(10 / f_ref, rel=1e-9)


def test_save_load_bit_identical(mesh):
    s = make(mesh, dt=1e-3, scheme="generalized-alpha", rho_inf=0.7, rayleigh_beta=1e-5)
    nodes, _ = s.interface()
    F = np.zeros_like(nodes)
    F[:, 1] = -100.0 / len(nodes)
    s.write_force(F)
    s.advance()
    state = s.save_state()
    s.write_force(2 * F); s.advance(); s.advance()
    u1, v1 = s.read_displacement(); e1 = s.energies()
    s.load_state(state)
    assert s.step == 1
    s.write_force(2 * F); s.advance(); s.advance()
    u2, v2 = s.read_displacement(); e2 = s.energies()
    assert np.array_equal(u1, u2) and np.array_equal(v1, v2)
    assert e1 == e2


def _sdof_amplification(omega_dt, rho_inf):
    """Chung-Hulbert amplification matrix of (u, dt v, dt^2 a) for u'' + omega^2 u = 0 (dt = 1),
    written out independently of the solver from the same (alpha_m, alpha_f, gamma, beta)."""
    am, af, g, b = time_parameters("generalized-alpha", rho_inf)
    w2 = omega_dt ** 2
    A = np.zeros((3, 3))
    for j in range(3):
        u, v, a = np.eye(3)[j]
        # (1-am) a1 + am a + w2 ((1-af) u1 + af u) = 0, u1 = u + v + (1/2 - b) a + b a1
        a1 = -(am * a + w2 * ((1 - af) * (u + v + (0.5 - b) * a) + af * u)) / ((1 - am) + w2 * (1 - af) * b)
        u1 = u + v + (0.5 - b) * a + b * a1
        v1 = v + (1 - g) * a + g * a1
        A[:, j] = (u1, v1, a1)
    return A


@pytest.mark.parametrize("rho_inf", [0.0, 0.5, 0.8, 1.0])
def test_generalized_alpha_spectral_radius(rho_inf):
    rad = lambda x: max(abs(np.linalg.eigvals(_sdof_amplification(x, rho_inf))))
    assert rad(1e5) == pytest.approx(rho_inf, abs=1e-3)      # high modes damped as rho_inf says
    assert rad(1e-2) > 1 - 1e-6                              # low modes kept


def test_generalized_alpha_damps_high_modes_in_fe(mesh):
    """dt = 100 T1: every mode is 'high'. rho_inf = 1 keeps the energy, rho_inf = 0
    annihilates it within a few steps, rho_inf = 0.5 decays as 0.5^n (times the polynomial
    factor of the triple root)."""
    T1 = 1.0 / f1_ref(E)
    out = {}
    for rho_inf in (1.0, 0.5, 0.0):
        s = make(mesh, dt=100 * T1, scheme="generalized-alpha", rho_inf=rho_inf)
        _release(s)
        E0 = s.energies()["strain"]
        u = [s.point_displacement([[L, 0]])[0, 1]]
        for _ in range(40):
            s.advance()
            u.append(s.point_displacement([[L, 0]])[0, 1])
        e = s.energies()
        out[rho_inf] = ((e["kinetic"] + e["strain"]) / E0, np.abs(np.array(u)))
    assert out[1.0][0] == pytest.approx(1.0, abs=1e-5)
    assert out[0.0][0] < 1e-20
    rate = (out[0.5][1][40] / out[0.5][1][20]) ** (1 / 20)
    assert rate == pytest.approx(0.5, rel=0.1)


def test_bad_dt_and_plane(mesh):
    with pytest.raises(ConfigError, match="dt"):
        make(mesh, dt=0.0)
    with pytest.raises(ConfigError, match="plane"):
        make(mesh, plane="3d")


MPI_SCRIPT = r"""
import json, sys, numpy as np
from mpi4py import MPI
from structure.config import StructureConfig
from structure.solver import ElasticSolver
s = ElasticSolver(StructureConfig(E=2e11, nu=0.3, rho=7800.0, plane="stress"), sys.argv[1], dt=1e-4)
nodes, facets = s.interface()
F = np.zeros_like(nodes); F[:, 1] = -1000.0 / len(nodes)
s.write_force(F); s.solve_static()
static = s.point_displacement([[1.0, 0.0]])[0].tolist()
for _ in range(3):
    s.advance()
u, v = s.read_displacement()
res = {"static": static, "tip": s.point_displacement([[1.0, 0.0]])[0].tolist(), "u": u.tolist(),
       "nodes": nodes.tolist(), "facets": facets.tolist(), "work": s.work, "energies": s.energies()}
if MPI.COMM_WORLD.rank == 0:
    open(sys.argv[2], "w").write(json.dumps(res))
"""


@pytest.mark.mpi
@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun missing")
def test_same_on_two_ranks(mesh, tmp_path):
    import os
    script = tmp_path / "run.py"
    script.write_text(MPI_SCRIPT)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    res = {}
    for n in (1, 2):
        out = tmp_path / f"r{n}.json"
        subprocess.run(["mpirun", "--bind-to", "none", "--oversubscribe", "-n", str(n), sys.executable,
                        str(script), str(mesh), str(out)], check=True, env=env, timeout=120,
                       capture_output=True)
        res[n] = json.loads(out.read_text())
    a, b = res[1], res[2]
    assert np.array_equal(a["nodes"], b["nodes"]) and np.array_equal(a["facets"], b["facets"])
    # the tip deflection to 1e-10 relative (u_x at the neutral axis is round-off: absolute)
    np.testing.assert_allclose(b["static"][1], a["static"][1], rtol=1e-10, atol=0)
    np.testing.assert_allclose(b["static"][0], a["static"][0], rtol=0, atol=1e-10 * abs(a["static"][1]))
    np.testing.assert_allclose(b["tip"][1], a["tip"][1], rtol=1e-10)
    np.testing.assert_allclose(b["u"], a["u"], rtol=1e-9, atol=1e-10 * np.abs(a["u"]).max())
    assert b["work"] == pytest.approx(a["work"], rel=1e-9)           # shared nodes counted once


def test_plate3d_interface_and_cg_amg(tmp_path):
    """3-D P2: interface facets are 6-node triangles [v0, v1, v2, m01, m12, m20], oriented
    outward; CG + GAMG gives the direct solver's static answer."""
    from meshes import plate3d
    p = plate3d.build(tmp_path / "p.msh", size=0.05, thickness=0.015, height=0.15, width=0.1)
    res = {}
    for kind in ("direct", "cg-amg"):
        s = ElasticSolver(StructureConfig(E=E, nu=NU, rho=RHO, solver=kind), p, dt=1e-4)
        nodes, facets = s.interface()
        F = np.zeros_like(nodes)
        F[:, 0] = 100.0 / len(nodes)
        s.write_force(F)
        s.solve_static()
        res[kind] = s.point_displacement([[0.0075, 0.15, 0.05]])[0]
    assert facets.shape[1] == 6 and np.allclose(nodes[:, 0], 0.0)
    x = nodes[facets]
    for k, (i, j) in enumerate([(0, 1), (1, 2), (2, 0)]):
        assert np.allclose(x[:, 3 + k], 0.5 * (x[:, i] + x[:, j]))
    n = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    assert np.all(n[:, 0] < 0)                                    # outward = -x on the face x = 0
    assert s.interface_measure() == pytest.approx(0.15 * 0.1, rel=1e-12)
    np.testing.assert_allclose(res["cg-amg"], res["direct"], rtol=1e-6, atol=1e-9 * abs(res["direct"][0]))
