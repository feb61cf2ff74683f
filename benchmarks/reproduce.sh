#!/usr/bin/env bash
# Re-runs, at the current checkout, the commands behind one table of benchmarks/RESULTS.md.
#
#   benchmarks/reproduce.sh [--dry-run] TABLE
#
# It prints the commit and `uptime` first, refuses a tree with uncommitted changes to tracked
# files (a figure must name a clean commit), writes every raw output into a fresh directory
# benchmarks/data/reproduce/TABLE_DATE/ (with commit.txt, uptime_start.txt and each step's
# log and exit status), and ends by printing that directory and the figures to compare.
# --dry-run prints the commands and runs nothing (on any tree). The checkout's own code is
# imported (PYTHONPATH is this checkout); PYTHON picks the interpreter (default
# .venv/bin/python). The machine and its load move every timing: compare a time only with
# one measured on the same machine, idle, and say both.
#
# Tables:
#   main-job  three runs in a row of the default main job under /usr/bin/time (RESULTS,
#             "The main job"): median 29.3 s wall on an idle 2-core AMD EPYC on 2026-12-24
#             at 6bb20ac (the stiff arm), each a success with the same heights, cube
#             19.99 cm, cylinder 19.76 cm.
#   lift      the README's two floating-hand lifting rows: the 40 program-refined pairs x 5
#             perturbed trials (RESULTS, "Lifting", "On program-refined pre-grasps":
#             model-based 73.5 %, squeeze 71.5 %, direct 0.5 %) and the 62 unseen-placement
#             pre-grasps x 5 (RESULTS, "Learned lifting teacher", "On unseen placements":
#             model-based 76.1 %, residual teacher 67.4 %, direct 0.3 %); reproduced at a0e0468
#             (2026-12-24): 73.0 / 71.0 / 0.5 % and 77.4 / 67.1 / 0.3 %.
#   syn-pl    the end-to-end Syn-Pl row on 30 new scenes x 5 perturbed trials, one proposal
#             round. Scenes 0-9 were used to tune the reach; scenes 10-29 are untuned, so
#             report the two groups apart. With the default proposals (DFC started from
#             diffusion samples, e246c78 with that sampler, 2026-12-24): 83 % on 10-29, 84 %
#             on 0-9; with DFC from random starts at a0e0468: 66 % and 52 % (one standard
#             error about 10 points on 20 scenes).

set -euo pipefail

readonly TABLES="main-job lift syn-pl"
readonly ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
readonly PYTHON="${PYTHON:-.venv/bin/python}"

Usage() {
  echo "usage: benchmarks/reproduce.sh [--dry-run] TABLE   (TABLE: ${TABLES// /, })" >&2
  exit 2
}

DRY_RUN=0
TABLE=""
for arg in "$@"; do
  case "${arg}" in
    --dry-run) DRY_RUN=1 ;;
    -h|--help) Usage ;;
    *) [[ -z "${TABLE}" ]] || Usage; TABLE="${arg}" ;;
  esac
done
if [[ " ${TABLES} " != *" ${TABLE} "* ]] || [[ -z "${TABLE}" ]]; then
  [[ -z "${TABLE}" ]] || echo "reproduce.sh: error: unknown table '${TABLE}'" >&2
  Usage
fi

cd "${ROOT}"
export PYTHONPATH="${ROOT}${PYTHONPATH:+:${PYTHONPATH}}"
COMMIT="$(git rev-parse HEAD)"
DIRTY="$(git status --porcelain --untracked-files=no)"
OUT="benchmarks/data/reproduce/${TABLE}_$(date -u +%Y-%m-%d_%H%M%S)"
echo "commit ${COMMIT}$([[ -z "${DIRTY}" ]] || echo " with uncommitted changes")"
uptime
if [[ -n "${DIRTY}" ]] && (( ! DRY_RUN )); then
  echo "reproduce.sh: error: the tree has uncommitted changes; a figure must name a clean" \
       "commit: commit or stash them first:" >&2
  echo "${DIRTY}" >&2
  exit 2
fi
if (( DRY_RUN )); then
  echo "output: ${OUT} (--dry-run: nothing is run or written$([[ -z "${DIRTY}" ]] ||
        echo "; a real run refuses this tree"))"
else
  [[ -x "${PYTHON}" ]] || { echo "reproduce.sh: error: no Python at ${PYTHON};" \
                                 "run ./setup.sh or set PYTHON" >&2; exit 2; }
  mkdir -p "$(dirname "${OUT}")"
  mkdir "${OUT}"  # fails if it exists: every reproduction writes a directory of its own
  echo "output: ${OUT}"
  echo "${COMMIT}" > "${OUT}/commit.txt"
  uptime > "${OUT}/uptime_start.txt"
fi

FAILED=0
# Step NAME COMMAND...: prints the command; unless --dry-run, runs it with its output shown
# and kept in OUT/NAME.log, and its exit status in OUT/NAME.rc (a failed step does not stop
# the next one: a dropped object is a result too).
Step() {
  local name="$1" status=0
  shift
  local line="${name}: \$" arg
  for arg in "$@"; do  # quoted for the shell only where it needs quotes
    [[ "${arg}" =~ ^[A-Za-z0-9_./=,:+%-]+$ ]] || arg="'${arg//\'/\'\\\'\'}'"
    line+=" ${arg}"
  done
  echo "${line}"
  (( DRY_RUN )) && return 0
  "$@" 2>&1 | tee "${OUT}/${name}.log" || status=$?
  echo "${status}" > "${OUT}/${name}.rc"
  (( status == 0 )) || { echo "${name}: exit status ${status}" >&2; FAILED=1; }
}

case "${TABLE}" in
  main-job)
    for n in 1 2 3; do
      Step "run${n}" /usr/bin/time -f "%e s wall %U user %S sys %M KB" -o "${OUT}/run${n}_time.txt" \
        "${PYTHON}" apps/plan_and_lift.py --report "${OUT}/run${n}.json"
    done
    COMPARE=("wall: ${OUT}/run{1,2,3}_time.txt (median of 3) against 29.3 s on an idle 2-core AMD EPYC (benchmarks/data/reproduce/main-job_2026-12-24_183507/)"
             "outcome: success and object_heights_m in ${OUT}/run{1,2,3}.json (cube 0.19991, cylinder 0.19764 m, equal in the three runs there)")
    ;;
  lift)
    Step refined env MGDRAKE_TORCH_THREADS=1 "${PYTHON}" apps/evaluate.py --lift --controller all \
      --pregrasps benchmarks/data/dfc_program_pairs --trials 5 --workers 2 --seed 0 \
      --out "${OUT}/refined"
    Step unseen env MGDRAKE_TORCH_THREADS=1 "${PYTHON}" apps/evaluate.py --lift \
      --controller direct,model_based,teacher --pregrasps benchmarks/data/synpl_unseen_pregrasps \
      --trials 5 --workers 1 --seed 0 --out "${OUT}/unseen"
    COMPARE=("${OUT}/refined/lift.json: model_based 73.5 %, squeeze 71.5 %, direct 0.5 % (200 episodes each; benchmarks/bench_lift_refined_2026-12-12.json)"
             "${OUT}/unseen/lift.json: model_based 76.1 %, teacher 67.4 %, direct 0.3 % (310 episodes each; benchmarks/lift_unseen_pl_2026-12-16.json)")
    ;;
  syn-pl)
    Step syn-pl env MGDRAKE_TORCH_THREADS=1 "${PYTHON}" apps/evaluate.py --end-to-end --rows Syn-Pl \
      --num-scenes 30 --trials 5 --seed 0 --rounds 1 --workers 2 --out "${OUT}"
    COMPARE=("${OUT}/end_to_end.json: Syn-Pl success over 30 x 5, and apart (its scenes[].index, trials[].success) for scenes 0-9 (used to tune the reach) and 10-29 (untuned)"
             "against 83 % on scenes 10-29 and 84 % on 0-9 (benchmarks/data/end_to_end_synpl_diffusion_dfc_direction_2026-12-24/end_to_end.json; DFC from random starts: 66 / 52 % at a0e0468); one standard error about 10 points on 20 scenes")
    ;;
esac

echo "raw outputs: ${OUT}"
for line in "${COMPARE[@]}"; do
  echo "compare: ${line}"
done
exit "${FAILED}"
