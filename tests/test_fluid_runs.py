"""Fluid runs: hydrostatic and dam-break checks, faults, bad input, save/load state."""
import json

import numpy as np
import pytest

from fluid.config import FluidConfig, PPEConfig
from fluid.geometry import SceneBuilder
from fluid.solver import FluidDivergence, FluidState, SPHSolver
from workflows import dam_break, hydrostatic
from workflows.config import ConfigError


def _summary(d):
    return json.loads((d / "summary.json").read_text())


def test_hydrostatic_meets_the_issue_numbers(tmp_path):
    """dx = 0.02 (20 particles over 0.4 m), 1.5 s: bed within 1 % of rho g H, wall force within
    2 % of rho g H^2/2, bed std under 2 % of rho g H, no particle through a wall."""
    rc = hydrostatic.main(["--dx", "0.02", "--t-end", "1.5", "--output-dir", str(tmp_path),
                           "--no-progress", "--set", "output.snapshots=false",
                           "--set", "output.png=false"])
    assert rc == 0
    s = _summary(tmp_path)
    assert abs(s["bed_pressure_rel_error"]) < 0.01
    assert abs(s["wall_force_rel_error"]) < 0.02
    assert s["bed_pressure_std_rel"] < 0.02
    assert s["wall_leaks"] == 0
    for k in ("steps", "particles", "dt", "wall_time_s", "ms_per_step", "phases_ms_per_step", "warnings"):
        assert k in s
    header = (tmp_path / "probes.csv").read_text().splitlines()[1]
    assert header == "t,bed,mid"
    assert (tmp_path / "force.csv").read_text().splitlines()[1] == "t,left_wall_Fx,left_wall_Fy"


@pytest.mark.parametrize("png", [True, False])
def test_output_png_false_draws_no_pictures(tmp_path, png):
    """``output.png = false``: no snapshot picture and no plot at the end (matplotlib is not
    even needed); true: the series' plots are there."""
    rc = hydrostatic.main(["--dx", "0.05", "--t-end", "0.05", "--output-dir", str(tmp_path),
                           "--no-progress", "--set", "output.snapshots=false",
                           "--set", f"output.png={str(png).lower()}"])
    assert rc == 0
    pictures = sorted(p.name for p in tmp_path.glob("*.png"))
    assert ("probes.png" in pictures and "force.png" in pictures) if png else pictures == []


def test_martin_moyce_front_coarse(tmp_path):
    """a/10: the surge front within 20 % RMS of Martin & Moyce (the a/20 and a/40 runs are in
    `make validate`)."""
    rc = dam_break.main(["--preset", "martin-moyce", "--dx", str(0.05715 / 10), "--dt", "5e-4",
                         "--output-dir", str(tmp_path), "--no-progress",
                         "--set", "output.snapshots=false", "--set", "output.png=false"])
    assert rc == 0
    s = _summary(tmp_path)
    assert s["front_rms_rel_error"] < 0.20
    a = np.loadtxt(tmp_path / "front.csv", delimiter=",", skiprows=2)
    assert a[0, 1] == pytest.approx(0.05715, rel=0.05)  # Z starts at 1
    T = a[:, 0] * np.sqrt(2 * 9.81 / 0.05715)
    assert np.all(np.diff(a[T < 4.1, 1]) > -0.005)  # the front advances over the data's range


@pytest.mark.parametrize("mod,extra", [(hydrostatic, []), (dam_break, ["--preset", "lobovsky"]),
                                       (dam_break, ["--preset", "martin-moyce"]),
                                       (dam_break, ["--preset", "seed-size"])])
def test_one_step_smoke(tmp_path, mod, extra):
    rc = mod.main(extra + ["--max-steps", "1", "--output-dir", str(tmp_path), "--no-progress"])
    assert rc == 0
    s = _summary(tmp_path)
    assert s["steps"] == 1 and s["status"] == "completed"
    assert s["escaped_particles"] == 0 and s["fluid_method"] == "default"
    for f in ("config.toml", "probes.csv", "force.csv", "particles.h5", "particles.xdmf"):
        assert (tmp_path / f).exists(), f
    assert list(tmp_path.glob("snap_*.png"))


def test_seed_size_preset_particle_count(tmp_path):
    dam_break.main(["--preset", "seed-size", "--max-steps", "0", "--output-dir", str(tmp_path),
                    "--no-progress"])
    assert 7500 <= _summary(tmp_path)["particles"] <= 8100


def test_lobovsky_columns(tmp_path):
    dam_break.main(["--preset", "lobovsky", "--max-steps", "1", "--dx", "0.03", "--output-dir",
                    str(tmp_path), "--no-progress"])
    header = (tmp_path / "probes.csv").read_text().splitlines()[1]
    assert header == "t,P1,P2,P3,P4,H1,H2,H3,H4"
    # a column 0.5 a high: its front is not scored against Martin & Moyce's 2 a column
    s = _summary(tmp_path)
    assert s["front_rms_rel_error"] is None and s["front_reference"].startswith("none")
    import tomllib
    cfg = tomllib.loads((tmp_path / "config.toml").read_text())
    assert cfg["fluid"]["dt_mode"] == "adaptive"   # a fixed 1e-3 diverged at the impact


@pytest.mark.parametrize("setting,words", [
    ("fluid.dxx=0.1", ["fluid.dxx", "allowed keys"]),
    ("fluid.kernel=\"gauss\"", ["fluid.kernel", "wendland"]),
    ("fluid.dx=-1", ["fluid.dx", "> 0"]),
    ("scene.depth=0", ["scene.depth"]),
    ("nosuch.key=1", ["[nosuch]", "allowed sections"]),
    ("fluid.neighbour_skin=2", ["fluid.neighbour_skin", "'auto'"]),
    ("fluid.neighbour_skin=\"big\"", ["fluid.neighbour_skin", "'auto'"]),
])
def test_bad_config_is_an_error_before_anything_runs(tmp_path, capsys, setting, words):
    out = tmp_path / "out"
    rc = hydrostatic.main(["--set", setting, "--output-dir", str(out), "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err
    assert not out.exists()


def test_bad_config_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[fluid\ndx = 1")
    assert hydrostatic.main(["--config", str(bad), "--output-dir", str(tmp_path / "o")]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert hydrostatic.main(["--config", str(tmp_path / "none.toml")]) == 2


def test_divergence_is_reported_and_outputs_kept(tmp_path, capsys):
    """A far too large dt: the run stops with a message naming what diverged, when and where,
    with the time series flushed and the last good snapshot written."""
    rc = dam_break.main(["--dt", "0.05", "--t-end", "2", "--output-dir", str(tmp_path), "--no-progress",
                         "--set", "output.png=false", "--set", 'fluid.dt_limit="warn"'])
    assert rc == 1
    err = capsys.readouterr().err
    assert "diverged" in err or "did not converge" in err
    assert "t = " in err
    s = _summary(tmp_path)
    assert s["status"] == "diverged"
    rows = (tmp_path / "force.csv").read_text().splitlines()
    assert len(rows) >= 3  # comment, header, at least the initial sample
    import h5py
    with h5py.File(tmp_path / "particles.h5") as f:
        assert len(f.keys()) >= 1


def _tiny_solver(**kw):
    cfg = FluidConfig(dx=0.02, dt=2e-3, expected_speed=1.0, **kw)
    sb = SceneBuilder(0.02)
    sb.fluid_block((0, 0), (0.2, 0.3))
    sb.tank(0.6, 0.4, cfg.wall_layers)
    return SPHSolver(cfg, sb.build())


def test_save_load_state_bit_identical():
    s = _tiny_solver()
    for _ in range(5):
        s.step()
    st = s.save_state()
    for _ in range(7):
        s.step()
    ref = (s.x.copy(), s.v.copy(), s.p.copy(), s.pid.copy(), s.t)
    s.load_state(st)
    for _ in range(7):
        s.step()
    assert np.array_equal(s.x, ref[0]) and np.array_equal(s.v, ref[1])
    assert np.array_equal(s.p, ref[2]) and np.array_equal(s.pid, ref[3]) and s.t == ref[4]


def test_repeated_step_starts_its_ppe_from_its_own_last_solution():
    """load_state(repeat=True), as an implicit coupling's sub-iteration calls it: the repeated
    PPE starts from the last solution of the same step, so it needs fewer iterations and gives
    the same pressure to the solver's tolerance; the neighbour search (skin "auto") is reused.
    A plain load_state (no hint) repeats the first solve bit for bit. With
    ``fluid.ppe.reuse_repeat`` a repeat also keeps the step's last factor."""
    s = _tiny_solver(ppe=PPEConfig(reuse_repeat=True))
    for _ in range(20):
        s.step()
    st = s.save_state()
    s.step()
    its0, p0 = s.last_ppe_iterations, s.p.copy()
    s.load_state(st)
    s.step()
    assert s.last_ppe_iterations == its0 and np.array_equal(s.p, p0)
    s.load_state(st, repeat=True)
    searches = s.neighbour_builds["searches"]
    s.step()   # the first repeat: from now on solves keep hints and searches a skin (same pairs)
    assert s.last_ppe_iterations == its0 and np.array_equal(s.p, p0)
    assert s.ppe_reuses == 0       # nothing kept before steps were repeated
    s.load_state(st, repeat=True)
    s.step()   # ... and keep their factor: this repeat is preconditioned by the last one's
    assert s.ppe_reuses == 1
    assert s.last_ppe_iterations < its0
    scale = np.abs(p0).max()
    assert np.abs(s.p - p0).max() < 1e-3 * scale
    assert s.neighbour_builds["reuses"] >= 1
    assert s.neighbour_builds["searches"] == searches + 1   # the skin search, then reuse
    # a state whose particle ids exceed this solver's count (another scene's arrays) repeats too
    big = FluidState({k: (a + 1000 if k == "pid" else a) for k, a in st.arrays.items()},
                     st.t, st.step, st.dt, st.removed)
    s.load_state(big, repeat=True)
    s.step()
    s.load_state(big, repeat=True)
    s.step()
    assert np.abs(s.p - p0).max() < 1e-3 * scale


@pytest.mark.parametrize("scheme", ["projection", "incremental"])
def test_a_repeated_step_sweeping_only_the_rows_a_moved_wall_reaches_is_bit_identical(scheme):
    """``fluid.partial_repeat``: a repeated step (the fluid restored, a moving wall moved by a
    little) sweeps again, in the predictor and the PPE assembly, only the rows the wall's
    particles reach; the other rows keep the last sweep's values. Sub-iterations as an
    implicit coupling runs them, each window's wall guesses a micron apart and one a fifth of
    a spacing (new pairs: the whole sweep again), give x, v and p bit for bit equal to sweeping
    every row, with most repeats partial."""
    from fluid.geometry import MOVING

    def solver(partial):
        cfg = FluidConfig(dx=0.02, dt=2e-3, expected_speed=1.0, pressure_scheme=scheme,
                          partial_repeat=partial, ppe=PPEConfig(reuse_repeat=True))
        sb = SceneBuilder(0.02)
        sb.fluid_block((0, 0), (0.2, 0.3))
        sb.tank(0.6, 0.4, cfg.wall_layers)
        sb.box((0.2, 0.0), (0.26, 0.3), "gate", kind=MOVING, faces=["x-"])
        return SPHSolver(cfg, sb.build())

    runs = []
    for partial in (True, False):
        s = solver(partial)
        x0 = s.boundary_positions("gate")
        repeats = 0
        for w in range(30):
            st = s.save_state()
            big = {12: 0.004, 20: 8e-4}.get(w, 3e-6)     # past the skin; pairs made or lost
            # (du, velocity factor): the wall's place and speed, then its speed alone
            for k, (du, f) in enumerate(((0.0, 1.0), (1e-6, 1.0), (2e-6, 1.0), (2e-6, 1.01),
                                         (big, 1.0))):
                if k:
                    s.load_state(st, repeat=True)
                    repeats += 1
                u = 2e-5 * w + du
                s.set_boundary_motion("gate", x0 + [u, 0.0],
                                      np.tile([f * u / ((w + 1) * 2e-3), 0.0], (len(x0), 1)))
                s.step()
            if w in (7, 25):
                # a repeat from a state whose fluid differs a little: one particle's velocity,
                # or its pressure alone (which the incremental predictor reads)
                a = {k: v.copy() for k, v in st.arrays.items()}
                i = int(np.flatnonzero(a["kind"] == 0)[40])
                if w == 7:
                    a["v"][i, 1] += 1e-9
                else:
                    a["p"][i] = 1.001 * a["p"][i] + 1e-3
                s.load_state(FluidState(a, st.t, st.step, st.dt, st.removed), repeat=True)
                repeats += 1
                s.set_boundary_motion("gate", x0 + [u, 0.0],
                                      np.tile([u / ((w + 1) * 2e-3), 0.0], (len(x0), 1)))
                s.step()
        runs.append((s.x.copy(), s.v.copy(), s.p.copy(), s.partial_repeats, repeats))
    (xa, va, pa, na, reps), (xb, vb, pb, nb, _) = runs
    assert np.array_equal(xa, xb) and np.array_equal(va, vb) and np.array_equal(pa, pb)
    assert nb == 0 and 0.7 * reps <= na < reps     # the large moves and reorder steps: all rows


def test_a_repeat_that_moves_a_particle_of_an_anchored_pocket_assembles_afresh():
    """Two fluid particles enclosed in a wall block form a pocket that no free surface pins:
    the PPE anchors its highest particle. Repeats from states where one or the other is raised
    by 1e-7 m (no pair, no class changes) move the anchor; with ``partial_repeat`` the kept
    anchor must not survive them (found by review: p differed by 4.5e-7 before the fix)."""
    from fluid.geometry import FLUID

    def run(partial):
        dx = 0.01
        sb = SceneBuilder(dx)
        sb.box((0.0, 0.0), (29 * dx, 29 * dx), "block")
        sc = sb.build()
        c0 = int(np.argmin(np.linalg.norm(sc["x"] - [14.5 * dx, 14.0 * dx], axis=1)))
        row = np.flatnonzero(np.abs(sc["x"][:, 1] - sc["x"][c0, 1]) < 1e-12)
        c1 = int(row[np.argsort(np.abs(sc["x"][row, 0] - sc["x"][c0, 0]))[1]])
        sc["kind"][[c0, c1]] = FLUID
        sc["tag"][[c0, c1]] = -1
        s = SPHSolver(FluidConfig(dx=dx, dt=1e-3, partial_repeat=partial), sc)
        s.step()
        st = s.save_state()
        s.step()
        anchors = []
        for k in range(1, 4):
            a = {n: v.copy() for n, v in st.arrays.items()}
            f = np.flatnonzero(a["kind"] == FLUID)
            a["x"][f[k % 2], 1] += 1e-7
            s.load_state(FluidState(a, st.t, st.step, st.dt, st.removed), repeat=True)
            s.step()
            anchors.append(np.flatnonzero(s.surface & (s.kind == FLUID)).tolist())
        return s.p.copy(), s.v.copy(), anchors

    pa, va, aa = run(True)
    pb, vb, ab = run(False)
    assert aa == ab and len({tuple(a) for a in ab}) == 2      # the anchor moved
    assert np.array_equal(pa, pb) and np.array_equal(va, vb)


def test_neighbour_refilter_reports_a_pair_exchange_that_keeps_the_counts():
    """Two particles i, j (neighbours of each other) move 0.02 across the 2h = 1 boundary
    between a and b: a's neighbour i becomes j and b's j becomes i, so every row keeps its
    count. The partial re-filter must give the fresh search's rows, list all four as changed,
    and report that their neighbours' indices changed (``same_pattern`` False); a move that
    changes only W and F reports True."""
    from fluid import neighbors
    # a, b, i, j, and 16 particles far off (a partial re-filter takes at most 1/8 moved)
    x = np.array([[0.0, 0.0], [2.0, 0.0], [0.99, 0.0], [1.01, 0.0]]
                 + [[10.0 + 3 * k, 10.0] for k in range(16)])
    ids = np.arange(len(x))
    out = {}
    neighbors.build(x, 0.5, 0, 1.0, out, skin=0.1, ids=ids)
    y = x.copy()
    y[2, 0], y[3, 0] = 1.01, 0.99
    got = neighbors.build(y, 0.5, 0, 1.0, out, skin=0.1, ids=ids)
    fresh = neighbors.build(y, 0.5, 0, 1.0)
    assert all(np.array_equal(g, f) for g, f in zip(got, fresh))
    assert out["searches"] == 1 and out.get("refilters") == 1
    assert sorted(out["changed"].tolist()) == [0, 1, 2, 3] and out["same_pattern"] is False
    z = y.copy()
    z[2, 1] = 1e-3                     # i moves along: the same pairs, other W and F
    neighbors.build(z, 0.5, 0, 1.0, out, skin=0.1, ids=ids)
    assert out.get("refilters") == 2 and out["same_pattern"] is True


def test_repeat_rows_are_the_rows_the_changes_reach():
    """``sph.repeat_rows`` on a chain of particles 0-1-2-...-7 (each the neighbour of the
    next): particle 2's velocity changed and row 6's pairs changed (it lost one), so D1 = {1,
    2, 3} + {6} and D2 = D1 + {0, 4, 5, 7}."""
    from fluid import sph
    n = 8
    start = np.zeros(n + 1, np.int64)
    nbr = []
    for i in range(n):
        row = [j for j in (i - 1, i + 1) if 0 <= j < n]
        nbr += row
        start[i + 1] = start[i] + len(row)
    nbr = np.array(nbr, np.int32)
    x = np.arange(2.0 * n).reshape(n, 2)
    v, p, wet = np.zeros((n, 2)), np.zeros(n), np.zeros(n)
    kind = np.zeros(n, np.int8)
    v0 = v.copy()
    v0[2, 1] = 1.0
    mark, rows = np.empty(n, np.int8), np.empty(n, np.int64)
    n1, n2 = sph.repeat_rows(x, v, p, kind, wet, x.copy(), v0, p.copy(), kind.copy(),
                             wet.copy(), np.array([6], np.int64), start, nbr, mark, rows)
    assert rows[:n1].tolist() == [1, 2, 3, 6]
    assert sorted(rows[:n2].tolist()) == [0, 1, 2, 3, 4, 5, 6, 7]
    assert mark.tolist() == [3, 2, 1, 2, 3, 3, 2, 3]


def test_escaped_particles_are_removed_and_counted():
    cfg = FluidConfig(dx=0.02, dt=2e-3, expected_speed=2.0)
    sb = SceneBuilder(0.02)
    sb.fluid_block((0, 0.1), (0.1, 0.2))          # a block with no floor under it...
    sb.box((0.3, -0.06), (0.5, 0.0), "shelf", faces=["y+"])
    s = SPHSolver(cfg, sb.build(), domain=((-0.2, -0.2), (0.6, 0.4)))
    n0 = s.n_fluid
    for _ in range(200):
        s.step()
        if s.removed == n0:
            break
    assert s.removed > 0 and s.n_fluid == n0 - s.removed


def test_moving_boundary_api():
    cfg = FluidConfig(dx=0.02, dt=2e-3, expected_speed=1.0)
    sb = SceneBuilder(0.02)
    sb.fluid_block((0, 0), (0.2, 0.2))
    sb.tank(0.4, 0.3, cfg.wall_layers)
    from fluid.geometry import MOVING
    sb.box((0.2, 0.0), (0.26, 0.2), "gate", kind=MOVING, faces=["x-"])
    s = SPHSolver(cfg, sb.build())
    x0 = s.boundary_positions("gate")
    s.set_boundary_motion("gate", x0 + [0.001, 0.0], np.tile([0.5, 0.0], (len(x0), 1)))
    s.step()
    s.step()  # reorder in between must not change the order of the boundary's particles
    np.testing.assert_allclose(s.boundary_positions("gate"), x0 + [0.001, 0.0])
    F = s.boundary_forces("gate")
    assert F.shape == x0.shape
    assert s.boundary_force("gate")[0] > 0  # water at the left pushes the gate to +x
    with pytest.raises(ValueError):
        s.set_boundary_motion("left_wall", s.boundary_positions("left_wall"),
                              np.zeros_like(s.boundary_positions("left_wall")))
    with pytest.raises(KeyError):
        s.boundary_positions("nope")


def test_ppe_auto_preconditioner_by_size():
    """pc = "auto": deflated ICC for small systems, BoomerAMG above ``auto_threshold`` unknowns; both
    solve the same PPE to the tolerance (pressures agree to ~rtol), hysteresis at the switch."""
    from fluid.config import PPEConfig

    from tanks import still_tank

    def run(**ppe):
        return still_tank(FluidConfig(dx=0.02, dt=2e-3, ppe=PPEConfig(**ppe)), (0.2, 0.2),
                          (0.4, 0.3), steps=5)
    small, big = run(), run(auto_threshold=50)
    assert small._pc_kind == "deflated-icc" and big._pc_kind == "hypre"
    fl = small.kind == 0
    scale = np.abs(small.p[fl]).max()
    assert np.abs(small.p[fl] - big.p[fl]).max() < 1e-4 * scale
    assert big.last_ppe_iterations < small.last_ppe_iterations
    big._pc_kind = "hypre"                     # hysteresis: stays AMG until 10 % below
    assert big._pc_for(46) == "hypre" and big._pc_for(44) == "deflated-icc"
    small._pc_kind = "deflated-icc"
    th = PPEConfig().auto_threshold
    assert small._pc_for(th) == "deflated-icc" and small._pc_for(int(1.1 * th) + 1) == "hypre"
