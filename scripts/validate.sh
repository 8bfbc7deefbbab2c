#!/usr/bin/env bash
# `make validate`: the long validations (not timed tests). Results under results/validate/.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
OUT=results/validate
mkdir -p "$OUT"
$PY -m workflows.hydrostatic --dx 0.02 --t-end 1.5 --output-dir "$OUT/hydrostatic" --no-progress
a=0.05715
$PY -m workflows.dam_break --preset martin-moyce --dx "$(python3 -c "print($a/20)")" --output-dir "$OUT/martin_moyce_a20" --no-progress || true
$PY -m workflows.dam_break --preset martin-moyce --dx "$(python3 -c "print($a/40)")" --dt 1.25e-4 --output-dir "$OUT/martin_moyce_a40" --no-progress || true
$PY -m workflows.dam_break --preset lobovsky --output-dir "$OUT/lobovsky" --no-progress || true
$PY -m workflows.cantilever --mode static --output-dir "$OUT/cantilever_static"
$PY -m workflows.cantilever --mode free --output-dir "$OUT/cantilever_free"
$PY -m workflows.cantilever --mode convergence --output-dir "$OUT/cantilever_convergence"
# the elastic gate converged in dt and in the mesh (about 10 minutes together)
$PY scripts/gate_dt_study.py --out "$OUT/gate_dt"
$PY scripts/gate_dt_study.py --vary scene.mesh_size --dt 0.005 0.0025 0.00125 --out "$OUT/gate_mesh"
$PY - <<'PY'
import json, pathlib
for p in sorted(pathlib.Path("results/validate").glob("*/summary.json")):
    d = json.loads(p.read_text())
    keys = [k for k in d if any(w in k for w in ("error", "rel", "deflection", "frequency", "status", "leaks"))]
    print(p.parent.name, {k: d[k] for k in keys})
PY
