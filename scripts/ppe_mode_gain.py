"""The gain of the projection's error modes, from a saved fluid state: the measurement behind
docs/decisions/0039-sabo-fine-dx-pressure-oscillation.md.

    .venv/bin/python scripts/ppe_mode_gain.py --state S.pkl [--modes 6] [--out modes.npz]
        [--without-uniform-part] [scene flags: --dx 0.005 --set fluid.key=value ...]

(``S.pkl`` from ``scripts/sabo_pressure_mode.py save``.) The state's next step is assembled as
the solver does (its neighbours, predictor and PPE); then, with the step's operators frozen:

* the PPE is A p = b(u*), with b(u) = -S (rho0/dt) D u + (Dirichlet terms), D the divergence
  the PPE uses and S the rows' scale;
* the corrector makes u = u* - (dt/rho0) G p, G its pressure gradient;
* the divergence left in u is the next step's source: an error e in p becomes
  e' = T e, T = I + A^-1 B, B e = b-linear(-(dt/rho0) G e) (the corrector run with u* = 0, no
  shifting, no clamp, no wall guard, then the PPE's divergence and scale).

A projection whose correction removes exactly the divergence its PPE was given (B = -A) has
T = 0. An eigenvalue of T below -1 is a mode that alternates sign from step to step and grows:
a period-2 oscillation. (Where dt changes from step to step, the mode's gain is
1 + (dt_n / dt_n+1)(lambda - 1): a falling step amplifies it.) The script prints T's eigenvalues
farthest from 1 (ARPACK on A^-1 B, applied through a sparse LU of A), and for each the share
of the mode on the fluid rows, its centre (weighted by the mode squared) and where it is
largest. ``--without-uniform-part``: the same with the corrector's gradient less its response
to a uniform pressure (an analysis only: the solver has no such gradient).
"""
from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def operators(s, uniform_part: bool = True):
    """(A as CSR, the rows' particle indices, their row numbers, A^-1 B as a function of an
    error on the rows, dt). ``uniform_part = False``: B with the corrector's gradient less its
    part in p_i alone, sum_j V (p_j - p_i) F x_ij in place of sum_j V (p_i + p_j) F x_ij (the
    gradient's response to a uniform p, which the symmetric form has where the support is cut
    or disordered, taken out)."""
    import scipy.sparse as sp
    from fluid import sph
    from fluid.kinds import DIVERGENCE_FORMS
    cfg = s.cfg
    dt = s._begin(None)
    w = s._predict(dt)
    s._assemble_ppe(dt, w)
    indptr, indices, data, _ = w.ppe
    nrow = w.nrow
    A = sp.csr_matrix((data.copy(), indices.copy(), indptr.copy()), shape=(nrow, nrow))
    scale = s._buffers["scale"].copy()
    row_of = w.row_of.copy()
    idx = np.flatnonzero(row_of >= 0)
    order = row_of[idx]
    n, dim = s.x.shape
    p_tmp = np.zeros(n)
    parts = sph.Particles(s.x, s.v, p_tmp, s.kind)
    zero_v = np.zeros((n, dim))
    form = DIVERGENCE_FORMS[cfg.divergence]
    lu = sp.linalg.splu(A.tocsc())

    def correction(pc):
        """-(dt/rho0) G pc: the corrector with u* = 0, no shifting, no clamp, no guard."""
        xnew = s.x.copy()
        vnew = np.zeros((n, dim))
        guarded = np.zeros(n, np.int8)
        p_tmp[:] = 0.0
        sph.corrector(particles=parts, vstar=zero_v, pc=pc, row_of=row_of, surface=w.surface,
                      pairs=s.pairs, L=w.L, V=s.V, rho0=cfg.rho0, dt=dt, h=s.h,
                      correct=cfg.gradient == "corrected", gscale=s.gscale, clamp=False,
                      gradC=w.gradC, shift_coeff=0.0, dx=s.dx, wall_gap=0.0,
                      out=sph.CorrectorOut(xnew, vnew, guarded))
        return vnew

    uniform = None if uniform_part else correction(np.ones(n))

    def B(e_rows):
        pc = np.zeros(n)
        pc[idx] = e_rows[order]
        vnew = correction(pc)
        if uniform is not None:        # G(p) - p_i G(1): the pair terms p_j - p_i
            vnew -= pc[:, None] * uniform
        div = np.zeros(n)
        sph.divergence(particles=parts, vstar=vnew, row_of=row_of, pairs=s.pairs, L=w.L, V=s.V,
                       form=form, out=div)
        out = np.zeros(nrow)
        out[order] = -scale[idx] * (cfg.rho0 / dt) * div[idx]
        return out

    def AinvB(e_rows):
        return lu.solve(B(e_rows))

    return A, idx, order, AinvB, dt


def describe(s, idx, order, vec) -> str:
    from fluid.kinds import FLUID
    m = np.abs(vec)
    kind = s.kind[idx]
    x = s.x[idx]
    mm = m[order]                     # by particle (idx), from the rows' order
    fl = kind == FLUID
    share = float((mm[fl] ** 2).sum() / max((mm ** 2).sum(), 1e-300))
    c = (mm[:, None] ** 2 * x).sum(axis=0) / max((mm ** 2).sum(), 1e-300)
    k = int(np.argmax(mm))
    return (f"fluid share {share:.2f}, centre ({c[0]:.3f}, {c[1]:.3f}) m, largest at "
            f"({x[k, 0]:.3f}, {x[k, 1]:.3f}) ({'fluid' if fl[k] else 'wall'})")


def main(argv=None) -> int:
    import scipy.sparse.linalg as sla
    from sabo_pressure_mode import build
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--state", type=Path, required=True)
    ap.add_argument("--modes", type=int, default=6)
    ap.add_argument("--out", type=Path, default=None, help="save the modes (npz)")
    ap.add_argument("--without-uniform-part", action="store_true",
                    help="B with the gradient's pair terms p_j - p_i (see operators())")
    a, rest = ap.parse_known_args(argv)
    s = build(rest)
    with open(a.state, "rb") as f:
        s.restore(pickle.load(f))
    A, idx, order, AinvB, dt = operators(s, uniform_part=not a.without_uniform_part)
    nrow = A.shape[0]
    # T - I = A^-1 B: its eigenvalues of largest modulus are T's farthest from 1 (T's modes
    # at +1, the divergence a correction does not reach, would hide them)
    op = sla.LinearOperator((nrow, nrow), matvec=AinvB, dtype=float)
    nu, vecs = sla.eigs(op, k=a.modes, which="LM", tol=1e-6, maxiter=5000)
    vals = 1.0 + nu
    ordr = np.argsort(-np.abs(vals))
    print(f"state t = {s.t:.5g} s, dx = {s.dx:g} m, h = {s.h / s.dx:g} dx, dt = {dt:.3g} s, "
          f"{nrow} PPE rows" + (", gradient pair terms p_j - p_i" if a.without_uniform_part else ""))
    for k in ordr:
        v = np.real(vecs[:, k])
        print(f"  eigenvalue {vals[k].real:+.4f}{vals[k].imag:+.4f}i: {describe(s, idx, order, v)}")
    if a.out:
        np.savez(a.out, vals=vals, vecs=vecs, x=s.x[idx], order=order, kind=s.kind[idx])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
