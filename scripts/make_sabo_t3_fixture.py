"""Regenerate tests/reference/sabo_t3/state.npz: the sabo-dam fluid (default scene, no
structure) stepped from t = 0 to t = 2.995 s with the coupling's adaptive dt levels.

    .venv/bin/python scripts/make_sabo_t3_fixture.py [T]

(about 2 minutes on 2 cores). The state is the fluid's whole ``save_state()`` plus the adaptive
level of ``FluidParticipant``; the fixture was made with ``fluid.divergence = "corrected"`` (the
default then), which is the form whose oscillation it demonstrates.
"""
import dataclasses
import sys
from pathlib import Path

import numpy as np

from coupling.participants import FluidParticipant
from fluid.solver import SPHSolver
from workflows import coupled, sabo_dam


def main(T=2.995):
    wf = sabo_dam.WORKFLOW
    sec = coupled.resolve(wf, coupled.build_parser(wf).parse_args(["--coupling", "none"]))
    st = sabo_dam.setup(sec)
    s = SPHSolver(dataclasses.replace(sec["fluid"], divergence="corrected"), st.particles)
    fp = FluidParticipant(s, "plate")
    while s.t < T:
        fp.advance(fp.next_dt())
    state = s.save_state()
    out = Path(__file__).resolve().parent.parent / "tests" / "reference" / "sabo_t3" / "state.npz"
    np.savez_compressed(out, t=state.t, step=state.step, dt=state.dt, removed=state.removed,
                        level_m=fp._m, level_calm=fp._calm, **state.arrays)
    print(f"t = {state.t:.6f} s, step {state.step}: {out}")


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:]))
