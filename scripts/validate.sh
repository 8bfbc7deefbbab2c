#!/usr/bin/env bash
# `make validate`: the long validations (not timed tests; many hours on 2 cores, the sabo
# scene's 20 s implicit runs the longest). Results under
# results/validate/; docs/validation.md and the README's numbers are generated from them at the
# end (scripts/validation_report.py). A check that fails is reported and the others go on.
set -uo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
OUT=results/validate
mkdir -p "$OUT"
run() { echo "== $*"; "$@" || echo "   (exit $?: see its output folder)"; }
Q=(--set output.progress=false)

run $PY -m workflows.hydrostatic --dx 0.02 --t-end 1.5 --output-dir "$OUT/hydrostatic" --no-progress
a=0.05715
run $PY -m workflows.dam_break --preset martin-moyce --dx "$(python3 -c "print($a/20)")" \
    --output-dir "$OUT/martin_moyce_a20" --no-progress
run $PY -m workflows.dam_break --preset martin-moyce --dx "$(python3 -c "print($a/40)")" --dt 1.25e-4 \
    --output-dir "$OUT/martin_moyce_a40" --no-progress
run $PY -m workflows.cantilever --mode static --output-dir "$OUT/cantilever_static"
run $PY -m workflows.cantilever --mode free --output-dir "$OUT/cantilever_free"
run $PY -m workflows.cantilever --mode convergence --output-dir "$OUT/cantilever_convergence"

# the elastic gate against Antoci et al. (2007): the defaults (with snapshots for the reservoir's
# diagnosis), the speed-accuracy chart, the measurements of docs/method/elastic_gate.md
run $PY -m workflows.elastic_gate "${Q[@]}" --set output.snapshot_dt=0.01 --output-dir "$OUT/gate"
run $PY scripts/gate_speed_accuracy.py --out "$OUT/gate_speed_accuracy"
run $PY scripts/gate_study.py --out "$OUT/gate_study" static
run $PY scripts/gate_study.py --out "$OUT/gate_study" plate3d
run $PY scripts/gate_study.py --out "$OUT/gate_study" held
run $PY scripts/gate_study.py --out "$OUT/gate_study" diagnose "$OUT/gate"
run $PY scripts/gate_study.py --out "$OUT/gate_study" diagnose "$OUT/gate_study/held_run"
run $PY scripts/gate_study.py --out "$OUT/gate_study" face "$OUT/gate"
run $PY scripts/tlsph_bending.py --out "$OUT/gate_study"
run $PY -m workflows.elastic_gate "${Q[@]}" --set structure.E=12e6 --set structure.nu=0.4 \
    --output-dir "$OUT/gate_study/e12_run"
run $PY scripts/gate_study.py --out "$OUT/gate_study" codes \
    "this project, the defaults=$OUT/gate" "this project, E 12 MPa, nu 0.4=$OUT/gate_study/e12_run"

# the stability matrix (gate and sabo), the dam-break pressure records, the seed's questions
run $PY scripts/stability_matrix.py --scene all --out "$OUT/stability"
run $PY scripts/pressure_validation.py --out "$OUT/pressure"
run $PY scripts/seed_questions.py --out "$OUT/seed"
# the pressure correction's error gain by dx and kernel width (decisions 0039 and 0041)
mkdir -p "$OUT/ppe_mode_gain"
for dx_h in 0.01:1.3 0.005:1.3 0.0025:1.4; do     # dx: the kernel width that reaches 0.17 s
  dx=${dx_h%%:*}
  run $PY scripts/sabo_pressure_mode.py save --at 0.17 --state "$OUT/ppe_mode_gain/state_$dx.pkl" \
    --dx "$dx" --set fluid.h_factor=${dx_h##*:}
  for h in 1.3 1.4 1.5 1.6; do
    run $PY scripts/ppe_mode_gain.py --state "$OUT/ppe_mode_gain/state_$dx.pkl" --dx "$dx" \
      --set fluid.h_factor=$h > "$OUT/ppe_mode_gain/gain_dx${dx}_h$h.txt"
  done
  run $PY scripts/ppe_mode_gain.py --state "$OUT/ppe_mode_gain/state_$dx.pkl" --dx "$dx" \
    --set fluid.ppe_uniform_term=true > "$OUT/ppe_mode_gain/gain_dx${dx}_uniform_term.txt"
done

# the soak run: the seed's 20 s scene two-way, killed midway and restarted
run $PY scripts/soak.py --parallel --out "$OUT/soak"

$PY scripts/validation_report.py --results "$OUT"
