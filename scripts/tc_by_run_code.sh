#!/bin/bash
# The control step's cost per robot-step at 1000 robots (scenario1) by run code: is a slower
# run the code's doing or the machine's?  Run alone on an idle machine:
#
#   bash scripts/tc_by_run_code.sh OUT [--max-macro-steps K] -- COMMIT...
#   bash scripts/tc_by_run_code.sh /tmp/tc --max-macro-steps 3 -- af0b143 861f77d ca01993
#
# Each commit is checked out in a worktree beside the repository (../wt_<commit>, kept) and
# run through this checkout's .venv with PYTHONPATH pointing at it, from outside the
# repository (so that the worktree's crover_opt is the one imported).  Every worktree's
# numba kernels are compiled first; then the commits run in turn, twice (the first round
# also builds each worktree's GC cache, so compare the second).  One line per run:
# commit, round, t_c per robot-step (us) and its parts (us), simulated seconds, wall t (s).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=$ROOT/.venv/bin/python
OUT=$(realpath -m "$1"); shift
EXTRA=()
while [ "$#" -gt 0 ] && [ "$1" != "--" ]; do EXTRA+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
[ "$#" -gt 0 ] || { echo "usage: $0 OUT [crover run options] -- COMMIT..." >&2; exit 2; }
mkdir -p "$OUT"
for c in "$@"; do
  wt=$(realpath -m "$ROOT/../wt_$c")
  [ -d "$wt" ] || git -C "$ROOT" worktree add -f "$wt" "$c" >/dev/null
  (cd /tmp && PYTHONPATH=$wt $PY "$wt/scripts/compile_kernels.py" 2>&1 | tail -1)
done
for round in 1 2; do
  for c in "$@"; do
    wt=$(realpath -m "$ROOT/../wt_$c")
    run=$OUT/${c}_r$round
    (cd /tmp && PYTHONPATH=$wt $PY -m crover_opt.cli run scenario1 --robots 1000 \
        "${EXTRA[@]}" --out "$run" --force > "$run.log" 2>&1) || true  # a run stopped at a bound
    [ -f "$run/metrics.json" ] || { echo "$c: no metrics.json, see $run.log" >&2; exit 1; }
    $PY - "$run/metrics.json" "$c" "$round" <<'EOF'
import json, sys
m = json.load(open(sys.argv[1]))
per_step = m["t_c_per_robot_step_us"]
parts = " ".join(f"{k}={v * per_step:.1f}" for k, v in m["control_time_shares"].items())
print(sys.argv[2], sys.argv[3], f"{per_step:.1f}", parts, m["git_commit"][:7],
      f"{m['sim_time_s']:.1f}", f"{m['t_s']:.1f}")
EOF
  done
done
