"""The geometrically nonlinear structure (kinematics = "nonlinear": St Venant-Kirchhoff, total
Lagrangian) against exact rigid motions, the elastica, and the linear solver at small loads.

Meshes: the coarse cantilever of test_structure_solver (L = 1 m, t = 0.05 m, 810 dofs, steel)
and, for the elastica, a slender one (L/t = 50, 2 P2 triangles through the thickness).
"""
import math

import numpy as np
import pytest

from meshes import beam
from structure.config import StructureConfig
from structure.solver import ElasticSolver
from workflows.config import ConfigError, from_dict

L, T_, E, NU, RHO = 1.0, 0.05, 2.0e11, 0.3, 7800.0


@pytest.fixture(scope="module")
def mesh(tmp_path_factory):
    return beam.build(tmp_path_factory.mktemp("beam") / "beam.msh", size=0.025, length=L, thickness=T_)


def make(mesh, kinematics="nonlinear", dt=1e-3, **kw):
    cfg = {"E": E, "nu": NU, "rho": RHO, "plane": "stress", "kinematics": kinematics, **kw}
    return ElasticSolver(StructureConfig(**cfg), mesh, dt=dt)


def tip_traction(solver, P, thickness):
    """A dead, uniform traction on the tip facet with resultant -P in y (N per unit width)."""
    def traction(x, t):
        tr = np.zeros((solver.gdim, x.shape[1]))
        tr[1] = -P / thickness
        return tr
    solver.set_traction(traction)


# -- 1. rigid rotation: no strain, no internal force ------------------------------------------
def test_rigid_rotation_is_strain_free(mesh, tmp_path):
    th = math.radians(60.0)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])

    def rotation(x):                                    # u = (R - I) X, exact in P2
        return (R - np.eye(2)) @ x[:2]

    out = {}
    for kin in ("linear", "nonlinear"):
        s = make(mesh, kin)
        s.uh.interpolate(rotation)
        f = s.internal_force()
        psi = s.energies()["strain"] if kin == "nonlinear" else 0.5 * float(np.sum(s.uh.vector.array * f.ravel()))
        w = s.writer(tmp_path / f"{kin}.xdmf")
        w.write()
        vm = np.abs(w.vm.x.array).max()
        w.close()
        out[kin] = (np.linalg.norm(f), psi, vm)
    f_lin, psi_lin, vm_lin = out["linear"]
    f_nl, psi_nl, vm_nl = out["nonlinear"]
    assert f_lin > 0 and psi_lin > 0 and vm_lin > 0.1 * E       # small strain: eps = (cos 60 - 1) I
    assert f_nl < 1e-10 * f_lin
    assert abs(psi_nl) < 1e-10 * psi_lin
    assert vm_nl < 1e-10 * vm_lin                                # Cauchy stress F S F^T / J = 0


def test_uniform_stretch_energy(mesh):
    """u = (e x, 0): E_xx = e + e^2/2, the only strain; psi = (mu + lambda*/2) E_xx^2 |Omega|."""
    s = make(mesh)
    e = 0.1
    s.uh.interpolate(lambda x: np.vstack([e * x[0], 0.0 * x[1]]))
    mu, lmbda = s.cfg.lame("stress")
    Exx = e + 0.5 * e * e
    assert s.energies()["strain"] == pytest.approx((mu + 0.5 * lmbda) * Exx ** 2 * L * T_, rel=1e-12)


# -- 2. the elastica ------------------------------------------------------------------------
def test_large_deflection_cantilever_elastica(tmp_path):
    """Clamped beam, vertical dead end load P with P L^2 / (E I) = 1. Elastica (inextensible,
    Euler-Bernoulli): tip deflection v/L = 0.3017, horizontal shortening u/L = 0.0564
    (K. E. Bisshopp and D. C. Drucker, "Large deflection of cantilever beams", Quarterly of
    Applied Mathematics 3 (1945) 272-275, table for the end-loaded cantilever). Linear theory:
    v/L = P L^2 / (3 E I) = 1/3 and no shortening. L/t = 50, plane stress, nu = 0 (beam theory)."""
    Lb, t, Eb = 1.0, 0.02, 1.0e9
    I = t ** 3 / 12
    P = Eb * I / Lb ** 2
    m = beam.build(tmp_path / "slender.msh", size=0.01, length=Lb, thickness=t)
    tips = {}
    for kin in ("linear", "nonlinear"):
        s = ElasticSolver(StructureConfig(E=Eb, nu=0.0, rho=1000.0, plane="stress", kinematics=kin), m, dt=1e-3)
        tip_traction(s, P, t)
        s.solve_static()
        tips[kin] = -s.point_displacement([[Lb, 0.0]])[0] / Lb       # (shortening, deflection)
        if kin == "nonlinear":
            e = s.energies()
            assert e["total"] == pytest.approx(0.0, abs=1e-12 * e["strain"])
            assert 1 <= s.newton_its_last <= 12
    assert tips["linear"][1] == pytest.approx(1.0 / 3.0, rel=0.01)
    assert abs(tips["linear"][0]) < 1e-6
    assert tips["nonlinear"][1] == pytest.approx(0.3017, rel=0.01)
    assert tips["nonlinear"][0] == pytest.approx(0.0564, rel=0.01)
    # load steps: the same equilibrium
    s = ElasticSolver(StructureConfig(E=Eb, nu=0.0, rho=1000.0, plane="stress", kinematics="nonlinear"), m, dt=1e-3)
    tip_traction(s, P, t)
    s.solve_static(load_steps=3)
    np.testing.assert_allclose(-s.point_displacement([[Lb, 0.0]])[0] / Lb, tips["nonlinear"], rtol=1e-7)


# -- 3. small amplitude: nonlinear = linear -------------------------------------------------
@pytest.mark.parametrize("kw", [{}, {"scheme": "generalized-alpha", "rho_inf": 0.6, "rayleigh_alpha": 2.0,
                                     "rayleigh_beta": 1e-5, "gravity": (0.0, -9.81)}],
                         ids=["newmark", "genalpha-damped-gravity"])
def test_small_amplitude_dynamics_match_linear(mesh, kw):
    """A sudden tip load of 1000 N (static v/L = 1.6e-4) from rest: 20 steps of dt = 1e-3
    (~0.8 of the first period); the tip histories agree to 1e-3 of their amplitude."""
    hist, its = {}, {}
    for kin in ("linear", "nonlinear"):
        s = make(mesh, kin, **kw)
        tip_traction(s, 1000.0, T_)
        if kw.get("gravity"):
            s.equilibrate()
        h, n = [], []
        for _ in range(20):
            s.advance()
            h.append(s.point_displacement([[L, 0.0]])[0])
            n.append(s.newton_its_last)
        hist[kin], its[kin] = np.array(h), n
        if kin == "nonlinear":
            e = s.energies()
            assert s.newton_its_total == sum(n)
    scale = np.abs(hist["linear"][:, 1]).max()
    assert scale > 1e-4
    diff = np.abs(hist["nonlinear"] - hist["linear"])
    assert diff.max() < 1e-3 * scale
    # the deflection to 1e-5 (measured 5e-8 and 4e-6, shrinking as the load squared); u_x
    # differs at second order: the shortening (3/5) v^2/L of the bent beam, 0 in linear
    assert diff[:, 1].max() < 1e-5 * scale
    assert diff[:, 0].max() < 2.0 * scale ** 2 / L
    # modified Newton (the default): the predictor's Jacobian, kept while |R| drops 4x per
    # iteration (measured 2-4 iterations here; full Newton 2-3)
    assert all(1 <= k <= 6 for k in its["nonlinear"]), its["nonlinear"]
    if not kw:                                   # Newmark, no damping: energy balance
        assert abs(e["total"]) < 1e-6 * e["work"]


# -- 4. configuration -----------------------------------------------------------------------
def test_config_kinematics_and_newton_keys():
    with pytest.raises(ConfigError, match=r"structure\.kinematics.*'linear', 'nonlinear'"):
        StructureConfig(kinematics="large")
    with pytest.raises(ConfigError, match="kinematics"):
        from_dict(StructureConfig, {"kinematics": "large"}, "structure")
    for key, value in (("newton_rtol", 0.0), ("newton_rtol", 1.0), ("newton_max_it", 0),
                       ("newton_max_it", 2.5)):
        with pytest.raises(ConfigError, match=key):
            StructureConfig(**{key: value})
    cfg = from_dict(StructureConfig, {"kinematics": "nonlinear", "newton_rtol": 1e-10,
                                      "newton_max_it": 5}, "structure")
    assert (cfg.kinematics, cfg.newton_rtol, cfg.newton_max_it) == ("nonlinear", 1e-10, 5)
    assert StructureConfig().kinematics == "linear"


# -- 5. save / load -------------------------------------------------------------------------
@pytest.mark.parametrize("warm", [False, True])
def test_save_load_bit_identical_nonlinear(mesh, warm):
    """Continuation after load_state: bit-identical without the Newton warm start; with it the
    repeated steps start from their last increments and agree to the Newton tolerance."""
    s = make(mesh, scheme="generalized-alpha", rho_inf=0.7, rayleigh_beta=1e-5,
             newton_warm_start=warm)
    nodes, _ = s.interface()
    F = np.zeros_like(nodes)
    F[:, 1] = -2.0e5 / len(nodes)                # static v/L ~ 0.03: Newton has work to do
    s.write_force(F)
    s.advance()
    state = s.save_state()
    s.write_force(2 * F); s.advance(); s.advance()
    u1, v1 = s.read_displacement(); e1 = s.energies(); n1 = s.newton_its_last
    s.load_state(state)
    assert s.step == 1
    s.write_force(2 * F); s.advance(); s.advance()
    u2, v2 = s.read_displacement(); e2 = s.energies()
    if warm:
        np.testing.assert_allclose(u2, u1, rtol=0, atol=1e-7 * np.abs(u1).max())
        assert s.newton_its_last < n1
        return
    assert np.array_equal(u1, u2) and np.array_equal(v1, v2)
    assert e1 == e2 and s.newton_its_last == n1 >= 2


def test_newton_failure_message_and_state(mesh):
    s = make(mesh, newton_max_it=1)
    nodes, _ = s.interface()
    F = np.zeros_like(nodes)
    F[:, 1] = -2.0e5 / len(nodes)
    s.write_force(F)
    with pytest.raises(RuntimeError, match=r"structure Newton did not converge at t = 0\.001, step 1, residual"):
        s.advance()
    assert s.step == 0 and s.t == 0.0 and not s.uh.vector.array.any()


def test_modified_newton_matches_full_and_reuses_the_factorisation_on_a_repeated_step(mesh):
    """newton = "modified" and "full" converge to the same step (to the Newton tolerance); a step
    repeated from a saved state (an implicit coupling sub-iteration) reuses the factorised
    Jacobian and, without the warm start, gives the bit-identical result."""
    tips = {}
    for nw in ("full", "modified"):
        s = make(mesh, "nonlinear", newton=nw, newton_warm_start=False)
        tip_traction(s, 2.0e5, T_)
        for _ in range(5):
            s.advance()
        st = s.save_state()
        s.advance()
        first = s.uh.vector.array.copy()
        s.load_state(st)
        n_assembled = s._J_key is not None
        s.advance()
        np.testing.assert_array_equal(s.uh.vector.array, first)
        if nw == "modified":
            assert n_assembled            # the key of the factorised Jacobian survived load_state
        tips[nw] = s.point_displacement([[L, 0.0]])[0]
    scale = np.abs(tips["full"]).max()
    assert scale > 1e-3 * L
    np.testing.assert_allclose(tips["modified"], tips["full"], rtol=0, atol=1e-7 * scale)


def test_warm_start_of_a_repeated_step_saves_newton_iterations(mesh):
    """newton_warm_start: a step repeated from the same state under a slightly changed load (an
    implicit sub-iteration) starts Newton from its last solution: fewer iterations than from the
    predictor, the same answer to the Newton tolerance; off, the repeat starts afresh."""
    res = {}
    for warm in (False, True):
        s = make(mesh, "nonlinear", newton_warm_start=warm)
        tip_traction(s, 2.0e5, T_)
        for _ in range(5):
            s.advance()
        st = s.save_state()
        s.advance()
        its_first = s.newton_its_last
        s.load_state(st)
        tip_traction(s, 2.02e5, T_)               # the next sub-iteration's load: 1 % more
        s.advance()
        res[warm] = (its_first, s.newton_its_last, s.uh.vector.array.copy())
    print(res[False][:2], res[True][:2])
    assert res[False][1] >= res[False][0] - 1 >= 1
    assert res[True][1] < res[False][1]
    u = res[False][2]
    np.testing.assert_allclose(res[True][2], u, rtol=0, atol=1e-6 * np.abs(u).max())


def test_warm_start_serves_each_substep_of_a_repeated_window(mesh):
    """With subcycling a window is several structure steps; each keeps its own warm start."""
    s = make(mesh, "nonlinear")
    tip_traction(s, 2.0e5, T_)
    for _ in range(3):
        s.advance()
    st = s.save_state()
    its = []
    for rep in range(3):                          # the window repeated, two sub-steps each
        if rep:
            s.load_state(st)
        tip_traction(s, 2.0e5 * (1.0 + 0.01 * rep), T_)
        for _ in range(2):
            s.advance()
            its.append(s.newton_its_last)
    print(its)
    assert its[2] < its[0] and its[3] < its[1] and its[4] < its[0] and its[5] < its[1]
