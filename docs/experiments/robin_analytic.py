"""Robin-Neumann explicit coupling on the analytic added-mass model (needs the patch beside
this file applied: git apply docs/experiments/robin-neumann-explicit.patch).

    .venv/bin/python docs/experiments/robin_analytic.py 4     # m_a / m = 4 (and 14)

Prints, per prediction order and per estimate m^/m_a, the largest error of max|u| over 300
windows against serial-implicit converged to 1e-10."""
import numpy as np
from coupling import AnalyticFluid, SpringSolid, make_scheme, load_config
import os
import sys
sys.path.insert(0, "tests")
from test_coupling_schemes import wall
def case(ma=4.0, **kw):
    nodes, facets = wall(m=6)
    fl = AnalyticFluid(nodes.copy(), lambda t, p: np.c_[np.sin(50 * t) + 0 * p[:, 0], 0 * p[:, 0]],
                       added_mass=ma, dt=1e-3, **kw)
    so = SpringSolid(nodes, facets, mass=1.0, stiffness=1e3)
    return fl, so
ma = float(sys.argv[1]) if len(sys.argv) > 1 else 4.0
fl, so = case(ma)
s = make_scheme(load_config(dict(scheme="serial-implicit", convergence=1e-10, **{"max-iterations": 100})), fl, so)
s.run(windows=300); ref = np.array([r.max_displacement for r in s.reports]); uref=s.u.copy()
for order in (0, 1, 2):
    row = []
    for f in (0.4, 0.6, 0.8, 1.0, 1.5, 2, 5, 20):
        os.environ["RORDER"] = str(order)
        fl, so = case(ma, areas=1.0, normals=[1.0, 0.0], density=1.0)
        s = make_scheme(load_config(dict(scheme="serial-explicit", added_mass_length=f*ma, extrapolation_order=order)), fl, so)
        s.run(windows=300)
        d = np.array([r.max_displacement for r in s.reports])
        row.append(f"{f}:{np.abs(d-ref).max()/ref.max():.1e}")
    print("order", order, " ".join(row))
