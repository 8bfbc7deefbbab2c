"""Coupling schemes with fake participants: config, each scheme, energy, Aitken, faults."""
from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from coupling import (AnalyticFluid, CouplingConfig, CouplingError, CouplingWarning,
                      FluidParticipant, NearestSurfaceMap, PrescribedSolid, SolidParticipant,
                      SerialImplicit, SpringSolid, check_interface, load_config, make_scheme,
                      scheme_from_cli)
from workflows.config import ConfigError


def wall(m=11, L=0.1, x=0.3):
    nodes = np.c_[np.full(m, x), np.linspace(0.0, L, m)]
    return nodes, np.c_[np.arange(m - 1), np.arange(1, m)]


def particles(dx=0.005, L=0.1, x=0.3, layers=2):
    y = np.arange(dx / 2, L, dx)
    return np.concatenate([np.c_[np.full(y.size, x + (j + 0.5) * dx), y] for j in range(layers)])


def hydro(t, p):  # a pressure-like load pushing +x, growing in time, only on the first layer
    return np.c_[1e3 * (0.1 - p[:, 1]) * min(1.0, 50 * t), 0.0 * p[:, 1]]


def cfg(**kw):
    return load_config(kw)


# -- config --------------------------------------------------------------------------------------

def test_config_defaults_and_hyphenated_keys():
    c = CouplingConfig()
    assert (c.acceleration, c.initial_relaxation, c.max_iterations, c.convergence) == ("aitken", 0.5, 20, 1e-3)
    assert (c.convergence_measure, c.extrapolation_order, c.aitken_carry) == ("increment", 2, True)
    assert (c.window, c.subcycle, c.transport, c.solid_ranks, c.peer_timeout_s, c.interface_tolerance) \
        == (1, 1, "inprocess", 1, 10.0, 1.0)
    c = load_config({"scheme": "serial-explicit", "max-iterations": 7, "on-no-convergence": "continue",
                     "initial-relaxation": 0.3})
    assert (c.scheme, c.max_iterations, c.on_no_convergence, c.initial_relaxation) == \
        ("serial-explicit", 7, "continue", 0.3)
    assert [scheme_from_cli(f) for f in ("none", "one-way", "explicit", "implicit")] == \
        ["none", "one-way", "serial-explicit", "serial-implicit"]


@pytest.mark.parametrize("table,word", [
    ({"scheme": "parallel-implicit"}, "allowed values"),
    ({"acceleration": "iqn-mvj"}, "acceleration"),
    ({"max-iterations": 0}, "max_iterations"),
    ({"convergence": 2.0}, "convergence"),
    ({"initial_relaxation": 0.0}, "initial_relaxation"),
    ({"window": 0}, "window"),
    ({"solid_ranks": 2}, "transport"),
    ({"bogus": 1}, "unknown key 'coupling.bogus'"),
    ({"max-iterations": 3, "max_iterations": 4}, "given twice"),
    ({"watch-points": {"tip": [0.1]}}, r"watch_points.tip: \[0.1\]: expected \[x, y\]"),
    ({"watch-points": {"a b": [0.1, 0.0]}}, "watch_points: name 'a b'"),
])
def test_config_rejects_bad_values(table, word):
    with pytest.raises(ConfigError, match=word):
        load_config(table)
    with pytest.raises(ConfigError):
        scheme_from_cli("bogus")


# -- schemes ----------------------------------------------------------------------------------

def test_fluid_only_and_one_way_conserve_force_and_keep_wall_fixed():
    nodes, facets = wall()
    pts = particles()
    fl = AnalyticFluid(pts, hydro, dt=1e-3)
    s = make_scheme(cfg(scheme="none"), fl)
    s.run(windows=3)
    assert fl.steps == 3 and s.reports[-1].t == pytest.approx(3e-3, rel=1e-15)
    fl = AnalyticFluid(pts, hydro, dt=1e-3)
    so = PrescribedSolid(nodes, facets, lambda t, X: (np.c_[0.01 * t + 0 * X[:, 0], 0 * X[:, 0]],
                                                       np.c_[0.01 + 0 * X[:, 0], 0 * X[:, 0]]))
    s = make_scheme(cfg(scheme="one-way", subcycle=2), fl, so)
    s.run(windows=4)
    assert np.all(fl._u == 0.0)                        # the fluid sees a fixed wall
    assert so.steps == 8                                # sub-cycled
    for i, F in enumerate(so.forces[1::2]):
        Fp = hydro((i + 1) * 1e-3, pts)
        assert np.abs(F.sum(0) - Fp.sum(0)).max() <= 1e-12 * np.abs(Fp).sum()


def test_explicit_moves_the_fluid_wall_consistently():
    nodes, facets = wall()
    pts = particles()
    motion = lambda t, X: (np.c_[1e-3 * np.sin(20 * t) * X[:, 1], 0 * X[:, 0]],
                           np.c_[2e-2 * np.cos(20 * t) * X[:, 1], 0 * X[:, 0]])
    fl = AnalyticFluid(pts, hydro, dt=1e-3)
    so = PrescribedSolid(nodes, facets, motion)
    s = make_scheme(cfg(scheme="serial-explicit", rotate_layers=False, wall_velocity="structure"), fl, so)
    s.run(windows=5)
    M = NearestSurfaceMap(nodes, facets, pts)
    u4, v4 = motion(4e-3, nodes)                       # the fluid's 5th step saw the 4th state
    assert np.array_equal(fl._u, M.consistent(u4))
    assert np.array_equal(fl._v, M.consistent(v4))
    # wall_velocity = "displacement" (default): the velocity of the wall's jump, u4 - u3 over dt
    fl3 = AnalyticFluid(pts, hydro, dt=1e-3)
    s3 = make_scheme(cfg(scheme="serial-explicit", rotate_layers=False), fl3, PrescribedSolid(nodes, facets, motion))
    s3.run(windows=5)
    u3, _ = motion(3e-3, nodes)
    np.testing.assert_allclose(fl3._v, (M.consistent(u4) - M.consistent(u3)) / 1e-3, rtol=1e-12, atol=1e-15)
    # consistent mapping of the linear-in-y field is exact on the wall
    assert np.abs(fl._u[:, 0] - 1e-3 * np.sin(20 * 4e-3) * pts[:, 1]).max() < 1e-18
    # with the layers rotating with the face (the default) the offset particles turn too
    fl2 = AnalyticFluid(pts, hydro, dt=1e-3)
    s2 = make_scheme(cfg(scheme="serial-explicit", wall_velocity="structure"), fl2, PrescribedSolid(nodes, facets, motion))
    s2.run(windows=5)
    up, vp, th = M.motion(u4, v4)
    np.testing.assert_allclose(fl2._u, up, rtol=0, atol=1e-15)
    np.testing.assert_allclose(fl2._v, vp, rtol=0, atol=1e-15)
    assert np.all(th < 0) and np.abs(fl2._u - fl._u).max() > 0  # u_x growing with y: clockwise


def test_motion_reproduces_a_rigid_rotation_of_the_boundary_layers():
    """Nodes of a P2 wall rotated rigidly by 0.3 rad: the points of three layers behind it
    (offsets up to 2.5 dx) move exactly as if glued to it; ``consistent`` alone, which only
    translates them, is off by millimetres."""
    m = 5
    y = np.linspace(0.0, 0.1, 2 * m - 1)
    nodes = np.c_[np.full(y.size, 0.3), y]
    facets = np.array([[2 * i, 2 * i + 2, 2 * i + 1] for i in range(m - 1)])
    dx = 0.01
    pts = np.concatenate([np.c_[np.full(10, 0.3 + (j + 0.5) * dx), np.arange(10) * dx + 0.005]
                          for j in range(3)])
    M = NearestSurfaceMap(nodes, facets, pts)
    a, c0 = 0.3, np.array([0.3, 0.1])
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    u = (nodes - c0) @ R.T + c0 - nodes
    w = 2.0
    xn = nodes + u                                    # the rotation rate at the rotated state
    v = w * np.c_[-(xn[:, 1] - c0[1]), xn[:, 0] - c0[0]]
    up, vp, th = M.motion(u, v)
    np.testing.assert_allclose(th, a, rtol=0, atol=1e-13)
    np.testing.assert_allclose(up, (pts - c0) @ R.T + c0 - pts, rtol=0, atol=1e-14)
    assert np.abs(M.consistent(u) - ((pts - c0) @ R.T + c0 - pts)).max() > 5e-3
    # velocity: the rigid rotation's at the rotated points
    xr = (pts - c0) @ R.T + c0
    np.testing.assert_allclose(vp, w * np.c_[-(xr[:, 1] - c0[1]), xr[:, 0] - c0[0]], rtol=0, atol=1e-13)


@pytest.mark.parametrize("scheme,window,subcycle", [("serial-explicit", 1, 1), ("serial-explicit", 2, 3),
                                                     ("serial-implicit", 1, 1), ("one-way", 1, 2)])
def test_interface_energy_balance(scheme, window, subcycle):
    nodes, facets = wall()
    pts = particles()
    fl = AnalyticFluid(pts, lambda t, p: np.c_[50 * np.sin(60 * t) * (1 + p[:, 1]), 10 * np.cos(40 * t) + 0 * p[:, 0]],
                       added_mass=0.002, dt=5e-4)
    so = SpringSolid(nodes, facets, mass=0.05, stiffness=3e3)
    s = make_scheme(cfg(scheme=scheme, window=window, subcycle=subcycle, convergence=1e-10,
                        **{"max-iterations": 40}), fl, so)
    s.run(windows=40)
    summ = s.summary()
    e = so.energies()
    assert summ["interface_work"] != 0.0
    assert abs(summ["interface_work"] - e["total"]) <= 1e-10 * abs(e["total"])
    assert summ["energy_balance_rel"] < 1e-10
    assert abs(summ["interface_work"] - e["work"]) <= 1e-12 * abs(e["work"])


def added_mass_case(ma=4.0):
    nodes, facets = wall(m=6)
    fl = AnalyticFluid(nodes.copy(), lambda t, p: np.c_[np.sin(50 * t) + 0 * p[:, 0], 0 * p[:, 0]],
                       added_mass=ma, dt=1e-3)
    so = SpringSolid(nodes, facets, mass=1.0, stiffness=1e3)
    return fl, so


def test_implicit_wall_velocity_is_the_velocity_of_the_wall_displacement():
    """wall_velocity = "displacement": in each implicit window the wall moves from its accepted
    place to the guess, and the fluid gets that move over dt as its velocity (the geometric
    conservation the PPE needs); "structure" passes the structure's own (Newmark) velocity."""
    nodes, facets = wall()
    pts = particles()
    motion = lambda t, X: (np.c_[1e-3 * np.sin(20 * t) * X[:, 1], 0 * X[:, 0]],
                           np.c_[2e-2 * np.cos(20 * t) * X[:, 1], 0 * X[:, 0]])
    M = NearestSurfaceMap(nodes, facets, pts)
    for wv in ("displacement", "structure"):
        fl = AnalyticFluid(pts, hydro, dt=1e-3)
        s = make_scheme(cfg(scheme="serial-implicit", rotate_layers=False, wall_velocity=wv,
                            convergence=1e-12), fl, PrescribedSolid(nodes, facets, motion))
        s.run(windows=4)                   # a prescribed motion: the fixed point is exact
        u3, _ = motion(3e-3, nodes)
        u4, v4 = motion(4e-3, nodes)
        want = (M.consistent(u4) - M.consistent(u3)) / 1e-3 if wv == "displacement" else M.consistent(v4)
        np.testing.assert_allclose(fl._v, want, rtol=1e-12, atol=1e-15)


def test_added_mass_explicit_unstable_implicit_converges_aitken_faster():
    """With the structure's (Newmark) wall velocity, the hard case for the accelerations."""
    fl, so = added_mass_case()
    # explicit: lagged added mass, amplification |lambda|^2 = m_a / (2 M) = 2 > 1
    s = make_scheme(cfg(scheme="serial-explicit", wall_velocity="structure"), fl, so)
    s.run(windows=100)
    u_exp = np.abs(s.u).max()
    runs = {}
    for acc in ("aitken", "constant", "iqn-ils"):
        fl, so = added_mass_case()
        s = make_scheme(cfg(scheme="serial-implicit", acceleration=acc, convergence=1e-8,
                            wall_velocity="structure", **{"max-iterations": 100}), fl, so)
        s.run(windows=100)
        runs[acc] = (s.summary()["iterations_mean"], np.abs(s.u).max(), s.u.copy())
    print("explicit max|u|", u_exp, "implicit", runs)
    assert runs["aitken"][0] < 0.5 * runs["constant"][0]
    assert runs["iqn-ils"][0] < runs["aitken"][0]      # secants reused across windows
    assert np.abs(runs["iqn-ils"][2] - runs["aitken"][2]).max() <= 1e-6 * runs["aitken"][1]
    assert np.abs(runs["aitken"][2] - runs["constant"][2]).max() <= 1e-6 * runs["aitken"][1]
    assert u_exp > 1e3 * runs["aitken"][1]             # explicit blew up; implicit stays bounded
    assert runs["aitken"][1] < 2e-3                     # |F| <= 1 N, k = 1e3: |u| <= 2 F/k
    # the displacement-consistent wall velocity (the default) conditions the fixed point better:
    # measured 3.0 (Aitken) and 3.07 (constant 0.5) iterations per window against 4.0 and 24.9,
    # the same response to 0.4 % (the added-mass term's time discretisation differs)
    for acc, most in (("aitken", 3.5), ("constant", 4.0)):
        fl, so = added_mass_case()
        s = make_scheme(cfg(scheme="serial-implicit", acceleration=acc, convergence=1e-8,
                            **{"max-iterations": 100}), fl, so)
        s.run(windows=100)
        assert s.summary()["iterations_mean"] <= most
        assert np.abs(s.u - runs["aitken"][2]).max() <= 1e-2 * runs["aitken"][1]


def test_iqn_imvj_carries_the_jacobian_across_windows():
    """IQN-IMVJ (the inverse Jacobian of the last window, updated by this window's secants) on
    the added-mass case: the answer of IQN-ILS and Aitken, in no more sub-iterations than
    IQN-ILS with its reused windows, and fewer than IQN-ILS without them (the secants of this
    window alone: IMVJ's first window)."""
    runs = {}
    for acc, reused in (("aitken", 0), ("iqn-ils", 8), ("iqn-ils", 0), ("iqn-imvj", 0)):
        fl, so = added_mass_case()
        s = make_scheme(cfg(scheme="serial-implicit", acceleration=acc, convergence=1e-8,
                            time_windows_reused=reused, **{"max-iterations": 100}), fl, so)
        s.run(windows=100)
        summ = s.summary()
        assert summ["unconverged_windows"] == 0
        runs[acc, reused] = (summ["iterations_mean"], s.u.copy(), summ)
    ref = runs["aitken", 0][1]
    for key in (("iqn-ils", 8), ("iqn-imvj", 0)):
        np.testing.assert_allclose(runs[key][1], ref, rtol=0, atol=1e-6 * np.abs(ref).max())
    print({k: v[0] for k, v in runs.items()})
    assert runs["iqn-imvj", 0][0] <= runs["iqn-ils", 8][0]
    assert runs["iqn-imvj", 0][0] < runs["iqn-ils", 0][0]
    assert runs["iqn-imvj", 0][2]["imvj_restarts"] == 0
    assert "iqn_fallbacks" in runs["iqn-imvj", 0][2]


def test_iqn_imvj_jacobian_update_and_step():
    """The window-end update is the matrix nearest the last J that maps this window's V onto its
    W: J V = W, and J unchanged on vectors orthogonal to V; a step is x = H(x_k) - J r_k with J
    so updated by the window's pairs so far; more pairs than unknowns keep the newest."""
    fl, so = added_mass_case()                       # 6 nodes x 2 = 12 unknowns
    s = make_scheme(cfg(scheme="serial-implicit", acceleration="iqn-imvj"), fl, so)
    imvj, sec = s.acceleration.members["iqn-imvj"], s.acceleration.secants
    rng = np.random.default_rng(3)
    shape = s.u.shape

    def window(k):                                   # a window's secant pairs
        sec.V = [rng.standard_normal(shape) for _ in range(k)]
        sec.W = [rng.standard_normal(shape) for _ in range(k)]
        return sec.V, sec.W

    V1, W1 = window(3)
    imvj.end_window(True, True, sec)                 # converged on IMVJ: J updated
    J1 = imvj.J.copy()
    V = np.stack([c.ravel() for c in V1], axis=1)
    np.testing.assert_allclose(J1 @ V, np.stack([c.ravel() for c in W1], axis=1), atol=1e-12)
    V2, W2 = window(2)
    u, r = rng.standard_normal(shape), rng.standard_normal(shape)
    x = imvj.step(r, u, sec)
    imvj.end_window(True, True, sec)
    J2 = imvj.J
    np.testing.assert_allclose(x.ravel(), u.ravel() - J2 @ r.ravel(), atol=1e-12)
    V = np.stack([c.ravel() for c in V2], axis=1)
    np.testing.assert_allclose(J2 @ V, np.stack([c.ravel() for c in W2], axis=1), atol=1e-12)
    z = rng.standard_normal(V.shape[0])
    z -= V @ np.linalg.lstsq(V, z, rcond=None)[0]    # orthogonal to this window's V
    np.testing.assert_allclose(J2 @ z, J1 @ z, atol=1e-12)
    V3, W3 = window(14)                              # more pairs than the 12 unknowns
    assert imvj.step(r, u, sec).shape == shape
    imvj.end_window(True, True, sec)
    Vn = np.stack([c.ravel() for c in V3[-12:]], axis=1)
    np.testing.assert_allclose(imvj.J @ Vn, np.stack([c.ravel() for c in W3[-12:]], axis=1),
                               atol=1e-8)
    imvj.end_window(False, True, sec)                # unconverged: J dropped
    assert imvj.J is None


def test_a_quasi_newton_step_past_a_newton_step_is_rejected():
    """A secant model that extrapolates is not taken. IQN-ILS with a reused pair V = r/100,
    W = 10 u (alpha = -100: a step 1,000 |u| long) hands the window to Aitken; IMVJ with a
    Jacobian J = -1000 I drops it and takes IQN-ILS's step, which a Newton-like pair (V = r,
    W = -r/2: a step r/2 long, within QN_STEP_LIMIT |r|) makes."""
    fl, so = added_mass_case()
    s = make_scheme(cfg(scheme="serial-implicit", acceleration="iqn-imvj"), fl, so)
    chain = s.acceleration
    rng = np.random.default_rng(5)
    x0, u, r = (rng.standard_normal(s.u.shape) for _ in range(3))
    chain.start_window(s.window_dt)
    chain.active = chain.members["iqn-ils"]          # a window on IQN-ILS
    chain.secants.history = [([r / 100.0], [10.0 * u])]
    x = chain.next_guess(x0, r, u, [1.0])
    assert chain.active.name == "aitken" and chain.omega == 0.5
    np.testing.assert_array_equal(x, x0 + 0.5 * r)   # Aitken's first step: omega_0
    assert (s.qn_step_rejects, s.imvj_restarts, s.iqn_fallbacks) == (1, 0, 1)
    chain.start_window(s.window_dt)                  # the next window, on IMVJ
    chain.secants.history = [([r], [-0.5 * r])]
    chain.members["iqn-imvj"].J = -1000.0 * np.eye(u.size)
    x = chain.next_guess(x0, r, u, [1.0])
    assert chain.active.name == "iqn-ils" and chain.members["iqn-imvj"].J is None
    np.testing.assert_allclose(x, u + 0.5 * r, rtol=0, atol=1e-12)
    assert (s.qn_step_rejects, s.imvj_restarts, s.iqn_fallbacks) == (2, 1, 1)


@pytest.mark.parametrize("flat", [False, True])
def test_implicit_checkpoint_restores_the_accelerations_memory(flat):
    """Restored from its checkpoint (or from the older layout, the accelerations' state among
    the scheme's keys) a scheme continues bit for bit: IMVJ's Jacobian, the reused secants,
    the counters."""
    def case():
        fl, so = added_mass_case()
        return fl, so, make_scheme(cfg(scheme="serial-implicit", acceleration="iqn-imvj",
                                       convergence=1e-8, **{"max-iterations": 100}), fl, so)
    fl, so, s = case()
    s.run(windows=10)
    ck, fs, ss = s.checkpoint(), fl.save_state(), so.save_state()
    assert ck["acceleration"]["imvj_J"] is not None and ck["acceleration"]["iqn_history"]
    s.run(windows=10)
    if flat:
        acc = ck.pop("acceleration")
        ck.update({("_" + k if k.startswith(("iqn_dt", "iqn_history", "imvj_J", "omega")) else k): v
                   for k, v in acc.items()})
    fl2, so2, s2 = case()
    fl2.load_state(fs)
    so2.load_state(ss)
    s2.restore(ck)
    s2.run(windows=10)
    np.testing.assert_array_equal(s2.u, s.u)
    np.testing.assert_array_equal(s2.acceleration.members["iqn-imvj"].J,
                                  s.acceleration.members["iqn-imvj"].J)
    assert [r.iterations for r in s2.reports] == [r.iterations for r in s.reports]
    assert s2.summary()["imvj_restarts"] == s.summary()["imvj_restarts"]


def test_iqn_imvj_refuses_an_interface_too_large_for_its_dense_jacobian(monkeypatch):
    monkeypatch.setattr(SerialImplicit, "IMVJ_MAX_DOFS", 10)
    fl, so = added_mass_case()                       # 6 nodes x 2 = 12 unknowns
    with pytest.raises(CouplingError, match=r"iqn-imvj.*12 x 12.*6 nodes x 2.*use \"iqn-ils\""):
        make_scheme(cfg(scheme="serial-implicit", acceleration="iqn-imvj"), fl, so)
    make_scheme(cfg(scheme="serial-implicit", acceleration="iqn-ils"), *added_mass_case())


def test_extrapolated_guess_and_carried_aitken_omega_save_iterations():
    """The first guess of a window u_n + (u_n - u_{n-1}) (extrapolation_order = 1) starts
    ~10x closer than u_n (measured: median first residual 0.096 of the window's increment
    against 1.0; the quadratic extrapolation_order = 2, the default, 0.0032), and Aitken's omega carried over from the last window (aitken_carry) needs no
    warm-up: 2.01 iterations per window against 3.0 (measured), the same converged answer."""
    runs = {}
    for ex, carry in ((0, False), (1, False), (0, True), (1, True), (2, True)):
        fl, so = added_mass_case()
        s = make_scheme(cfg(scheme="serial-implicit", convergence=1e-8, extrapolation_order=ex,
                            aitken_carry=carry, **{"max-iterations": 100}), fl, so)
        s.run(windows=100)
        runs[ex, carry] = (s.summary()["iterations_mean"],
                           float(np.median([log[0] for log in s.iteration_log[2:]])), s.u.copy())
    ref = runs[0, False]
    assert ref[0] >= 2.9 and runs[0, True][0] <= 2.1 and runs[1, True][0] <= 2.1
    assert runs[1, False][1] < 0.2 * ref[1] and runs[1, True][1] < 0.2 * runs[0, True][1]
    assert runs[2, True][1] < 0.1 * runs[1, True][1]    # quadratic (the default): 3.2e-3
    for r in runs.values():
        np.testing.assert_allclose(r[2], ref[2], rtol=0, atol=1e-6 * np.abs(ref[2]).max())
    with pytest.raises(ConfigError, match="extrapolation_order"):
        load_config({"extrapolation-order": 3})


def test_increment_convergence_measure_converges_the_wall_velocity():
    """convergence_measure = "increment" (default) stops at |r| <= tol |u - u_n|: the wall's
    velocity (u - u_n)/dt, which the fluid's pressure answers as 1/dt, converges to ~tol.
    "value" (|r| <= tol |u|) leaves an error in it of up to tol |u| / |u - u_n| (measured with
    tol = 1e-3 over 100 windows: 3.7e-2 against 4.1e-4 of the velocity's maximum)."""
    def run(**kw):
        fl, so = added_mass_case()
        s = make_scheme(cfg(scheme="serial-implicit", **{"max-iterations": 100}, **kw), fl, so)
        us = []
        for _ in range(100):
            s.advance()
            us.append(s.u[0, 0])
        return np.array(us)
    ref = run(convergence=1e-10)
    vref = np.diff(ref) / 1e-3
    err = {}
    for m in ("value", "increment"):
        v = np.diff(run(convergence=1e-3, convergence_measure=m)) / 1e-3
        err[m] = np.abs(v - vref).max() / np.abs(vref).max()
    assert err["increment"] < 2e-3 < 1e-2 < err["value"]
    with pytest.raises(ConfigError, match="convergence_measure"):
        load_config({"convergence-measure": "force"})


def test_no_relaxation_diverges_with_clear_error():
    fl, so = added_mass_case()
    s = make_scheme(cfg(scheme="serial-implicit", acceleration="none", convergence=1e-8,
                        **{"max-iterations": 15}), fl, so)
    with pytest.raises(CouplingError, match=r"window 1 \(t = 0.001 s\) did not converge in 15 iterations: residual"):
        s.run(windows=3)


def test_no_convergence_stop_or_continue():
    fl, so = added_mass_case()
    s = make_scheme(cfg(scheme="serial-implicit", convergence=1e-12, **{"max-iterations": 2}), fl, so)
    with pytest.raises(CouplingError, match=r"window 1 .* residual [0-9.e+-]+ > 1.0e-12"):
        s.advance()
    fl, so = added_mass_case()
    s = make_scheme(cfg(scheme="serial-implicit", convergence=1e-12, on_no_convergence="continue",
                        **{"max-iterations": 2}), fl, so)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        s.run(windows=3)
    assert sum(issubclass(x.category, CouplingWarning) for x in w) == 3
    assert s.summary()["unconverged_windows"] == 3 and s.unconverged == [1, 2, 3]
    assert all(r.iterations == 2 and not r.converged for r in s.reports)


def test_implicit_restores_states_each_iteration():
    fl, so = added_mass_case(ma=0.5)
    s = make_scheme(cfg(scheme="serial-implicit", convergence=1e-10, **{"max-iterations": 50}), fl, so)
    s.run(windows=5)
    assert fl.steps == 5 and so.steps == 5            # repeated steps were rolled back
    assert fl.t == pytest.approx(5e-3, rel=1e-14) and so.t == pytest.approx(5e-3, rel=1e-14)
    assert all(r.converged and r.residual <= 1e-10 for r in s.reports)
    assert max(r.iterations for r in s.reports) > 1


def test_window_averages_the_fluid_force():
    nodes, facets = wall()
    pts = particles()
    load = lambda t, p: np.c_[100 * t + 0 * p[:, 0], 0 * p[:, 0]]
    fl = AnalyticFluid(pts, load, dt=1e-3)
    so = PrescribedSolid(nodes, facets)
    s = make_scheme(cfg(scheme="serial-explicit", window=4), fl, so)
    s.run(windows=2)
    assert fl.steps == 8 and so.steps == 2
    mean_t = np.mean([5e-3, 6e-3, 7e-3, 8e-3])
    assert so.forces[-1][:, 0].sum() == pytest.approx(100 * mean_t * len(pts), rel=1e-12)
    assert s.t == pytest.approx(8e-3, rel=1e-15)


def test_remapping_keeps_the_wall_attached():
    nodes, facets = wall()
    pts = particles()
    c = 0.02   # rigid translation: after re-maps the points must still move with it exactly
    motion = lambda t, X: (np.c_[c * t + 0 * X[:, 0], -0.5 * c * t + 0 * X[:, 0]],
                           np.c_[c + 0 * X[:, 0], -0.5 * c + 0 * X[:, 0]])
    fl = AnalyticFluid(pts, hydro, dt=1e-3)
    s = make_scheme(cfg(scheme="serial-explicit", remap_fraction=0.002), fl,
                    PrescribedSolid(nodes, facets, motion), dx=0.005)
    s.run(windows=12)
    assert s.remaps >= 3
    u, _ = motion(11e-3, nodes)
    assert np.abs(fl._u - u[0]).max() < 1e-15 and np.abs(u[0]).max() > 0


# -- interface check and adapters --------------------------------------------------------------

def test_check_interface_good_gap_and_overlap():
    dx = 0.005
    nodes, facets = wall()
    pts = particles(dx)
    M = NearestSurfaceMap(nodes, facets, pts)
    info = check_interface(pts, M, dx, 1.0)
    assert info["min_particle_distance"] == pytest.approx(dx / 2, rel=1e-12)
    moved = nodes - [3 * dx, 0]                          # a mesh 3 dx away from the wall
    with pytest.raises(CouplingError, match=r"does not touch .* interface node \d+ at \(0\.285"):
        check_interface(pts, NearestSurfaceMap(moved, facets, pts), dx, 1.0)
    short = nodes * [1, 0.5]                              # interface shorter than the wall
    with pytest.raises(CouplingError, match="beyond the end of the structure's interface"):
        check_interface(pts, NearestSurfaceMap(short, facets, pts), dx, 1.0)


class _FakeSPH:
    """The part of SPHSolver's interface the fluid adapter uses."""

    def __init__(self, pts):
        from types import SimpleNamespace
        self.t, self.dt, self.dx, self.dim = 0.0, 1e-3, 0.005, 2
        self.cfg = SimpleNamespace(dt_mode="fixed")
        self.x0 = pts.copy()
        self.x, self.v = pts.copy(), np.zeros_like(pts)
        self.normal = np.zeros_like(pts)

    def boundary_positions(self, name):
        assert name == "gate"
        return self.x.copy()

    def boundary_normals(self, name):
        return self.normal.copy()

    def set_boundary_motion(self, name, x, v, normals=None):
        self.x, self.v = x.copy(), v.copy()
        if normals is not None:
            self.normal = normals.copy()

    def boundary_forces(self, name):
        return np.c_[1e3 * (self.x[:, 0] - self.x0[:, 0] + 1e-3), 0 * self.x[:, 0]]

    def step(self):
        self.t += self.dt

    def save_state(self):
        return (self.t, self.x.copy(), self.v.copy())

    def load_state(self, s):
        self.t, self.x, self.v = s[0], s[1].copy(), s[2].copy()


class _FakeElastic:
    def __init__(self, nodes, facets):
        self.nodes, self.facets, self.t, self.dt = nodes, facets, 0.0, 1e-3
        self.inner = SpringSolid(nodes, facets, mass=0.1, stiffness=1e4)

    def interface(self):
        return self.nodes, self.facets

    def write_force(self, F):
        self.inner.write_force(F)

    def advance(self, dt):
        self.inner.advance(dt)
        self.t = self.inner.t

    def read_displacement(self):
        return self.inner.read_displacement()

    def save_state(self):
        return self.inner.save_state()

    def load_state(self, s):
        self.inner.load_state(s)
        self.t = self.inner.t

    def energies(self):
        return self.inner.energies()


def test_adapters_with_duck_typed_solvers():
    nodes, facets = wall()
    pts = particles()
    fp = FluidParticipant(_FakeSPH(pts), "gate")
    sp = SolidParticipant(_FakeElastic(nodes, facets))
    s = make_scheme(cfg(scheme="serial-implicit", convergence=1e-10), fp, sp)
    s.run(windows=4)
    assert fp.t == pytest.approx(4e-3) and sp.t == pytest.approx(4e-3)
    assert np.abs(fp.solver.x - (pts + s.u_points)).max() == 0.0
    assert s.summary()["energy_balance_rel"] < 1e-10
    with pytest.raises(CouplingError, match="fluid step"):
        fp.advance(2e-3)
    with pytest.raises(CouplingError, match="expected"):
        fp.write_displacement(np.zeros((3, 2)), np.zeros((3, 2)))


def test_import_pulls_no_solver_packages():
    code = ("import sys, coupling; bad = [m for m in sys.modules if m.split('.')[0] in "
            "('numba', 'dolfinx', 'fluid', 'structure')]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_increment_measure_converges_for_a_structure_at_rest():
    """A damped structure settling under a steady load answers to its own solver tolerance
    (modelled: its displacement perturbed by 1e-9 relative, like Newton's). Against the
    window's vanishing move alone the correction could never get below that; floored at
    1e-3 |u| the windows keep converging (no window at the iteration cap)."""
    class Noisy(SpringSolid):
        rng = np.random.default_rng(0)

        def read_displacement(self):
            u, v = super().read_displacement()
            return u * (1.0 + 1e-9 * self.rng.standard_normal(u.shape)), v

    nodes, facets = wall(m=6)
    fl = AnalyticFluid(nodes.copy(), lambda t, p: np.c_[1.0 + 0 * p[:, 0], 0 * p[:, 0]],
                       added_mass=2.0, dt=1e-3)
    so = Noisy(nodes, facets, mass=1.0, stiffness=1e3, damping=60.0)
    s = make_scheme(cfg(scheme="serial-implicit", convergence=1e-4, on_no_convergence="continue",
                        **{"max-iterations": 50}), fl, so)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CouplingWarning)
        s.run(windows=1500)
    its = np.array([r.iterations for r in s.reports])
    du = abs(s.reports[-1].max_displacement - s.reports[-2].max_displacement)
    assert du < 1e-6 * s.reports[-1].max_displacement      # at rest by the end
    assert not s.unconverged and its[-300:].mean() <= 2.0


def test_watch_points_interpolate_a_linear_field_between_nodes():
    from coupling import WatchPoints
    nodes, facets = wall(m=5)                   # x = 0.3, y in [0, 0.1], nodes every 25 mm
    w = WatchPoints({"a": [0.3, 0.0125], "b": [0.3005, 0.07]}, nodes, facets, tolerance=1e-3)
    u = np.c_[2.0 * nodes[:, 1], -nodes[:, 1] + 0.5]
    np.testing.assert_allclose(w.values(u), [0.025, 0.4875, 0.14, 0.43], rtol=0, atol=1e-14)
    assert w.columns() == ["a_ux", "a_uy", "b_ux", "b_uy"]
    assert w.summary()["b"]["distance_to_interface"] == pytest.approx(5e-4, rel=1e-9)
    with pytest.raises(ValueError, match=r"'a' at \[0.31, 0.05\] is 0.01 m from it"):
        WatchPoints({"a": [0.31, 0.05]}, nodes, facets, tolerance=1e-3)
    with pytest.raises(ConfigError, match="expected a table name = "):
        load_config({"watch-points": [0.1, 0.0]})


@pytest.mark.parametrize("order", [1, 2])
def test_extrapolation_scales_with_a_changed_window_dt(order):
    """A fluid that halves its step (next_dt): the extrapolated guess takes half the last
    window's increment, so the window after the change starts as close as the others."""
    class Adaptive(AnalyticFluid):
        def next_dt(self):
            return 1e-3 if self.t < 0.05 - 1e-12 else 5e-4

    nodes, facets = wall(m=6)
    fl = Adaptive(nodes.copy(), lambda t, p: np.c_[np.sin(50 * t) + 0 * p[:, 0], 0 * p[:, 0]],
                  added_mass=4.0, dt=1e-3)
    so = SpringSolid(nodes, facets, mass=1.0, stiffness=1e3)
    s = make_scheme(cfg(scheme="serial-implicit", convergence=1e-8, extrapolation_order=order,
                        **{"max-iterations": 100}), fl, so)
    s.run(windows=70)
    assert s.dt_changes == 1 and s.window_dt == 5e-4
    first = [log[0] for log in s.iteration_log]
    k = next(i for i, r in enumerate(s.reports) if r.t > 0.05 + 1e-12)   # the first halved window
    assert first[k] <= 3.0 * float(np.median(first[2:k]))


def test_iqn_ils_starts_from_the_extrapolated_guess():
    """With the displacement-consistent wall velocity (the default) an IQN-ILS window starts
    from the quadratic extrapolation, as Aitken's do (measured median first residual 0.0026 of
    the window's move), not from u_n + dt v_n (0.089, still used with the structure's own
    wall velocity, on which IQN's velocity guess depends); the same converged answer."""
    first, u = {}, {}
    for wv, acc in (("displacement", "aitken"), ("displacement", "iqn-ils"), ("structure", "iqn-ils")):
        fl, so = added_mass_case()
        s = make_scheme(cfg(scheme="serial-implicit", acceleration=acc, convergence=1e-8,
                            wall_velocity=wv, time_windows_reused=4, **{"max-iterations": 100}),
                        fl, so)
        s.run(windows=50)
        first[wv, acc] = float(np.median([log[0] for log in s.iteration_log[2:]]))
        u[wv, acc] = s.u.copy()
    assert first["displacement", "iqn-ils"] == pytest.approx(first["displacement", "aitken"], rel=1e-6)
    assert first["displacement", "iqn-ils"] < 0.1 * first["structure", "iqn-ils"]
    ref = u["displacement", "aitken"]
    np.testing.assert_allclose(u["displacement", "iqn-ils"], ref, rtol=0, atol=1e-6 * np.abs(ref).max())
