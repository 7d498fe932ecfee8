#!/usr/bin/env bash
# Run sweeps one after another, each from its own clone pinned at the commit its grid uses.
#
#   benchmarks/pinned_queue.sh QUEUE [VENV]
#
# QUEUE has one sweep a line, "CLONE SWEEP_FILE [OPTIONS]" (SWEEP_FILE relative to the clone; OPTIONS are
# `pbrl-bench run` options, which win over the file's; '#' starts a comment):
#
#   /work/sweepA benchmarks/sweeps/walker_oracle_ceiling_cpu.toml
#   /work/sweepB benchmarks/sweeps/grid_button_press_cpu.toml --seeds 0
#   /work/sweepB benchmarks/sweeps/grid_button_press_cpu.toml --seeds 1
#
# One seed a line runs each seed's algorithms side by side (rime and pebble of seed 0, then of seed 1, ...):
# a grid stopped half-way has paired seeds, and the cells compared share the machine alike. The runner
# merges the lines' cells into the sweep folder's one plan.
#
# Each sweep runs with the clone first on PYTHONPATH (its code, not the checkout's), one torch thread a cell,
# MUJOCO_GL=egl, and the sweep file's workers (two at a time here). Before a sweep starts, the folders of its
# unfinished cells (no record.json: killed with a session) are deleted, so that no commit's runner can reuse
# a killed attempt's work folder (f4c9cab appends to it; later commits set it aside). Finished cells are
# skipped by the runner, so a queue started again resumes where it stopped. VENV defaults to this
# checkout's .venv. Start it in the background and in the cells' own session:
#
#   nohup benchmarks/pinned_queue.sh queue.txt > queue.log 2>&1 &
set -euo pipefail
queue=${1:?usage: pinned_queue.sh QUEUE [VENV]}
venv=${2:-$(cd "$(dirname "$0")/.." && pwd)/.venv}
while read -r clone sweep options <&3; do
  [[ -z "${clone}" || "${clone}" == \#* ]] && continue
  [[ -d "${clone}/.git" ]] || { echo "pinned_queue: ${clone} is not a clone" >&2; exit 2; }
  [[ -f "${clone}/${sweep}" ]] || { echo "pinned_queue: no ${sweep} in ${clone}" >&2; exit 2; }
  out=$("${venv}/bin/python" -c 'import sys, tomllib; print(tomllib.load(open(sys.argv[1], "rb"))["out"])' \
    "${clone}/${sweep}")
  for cell in "${clone}/${out}"/cells/*/; do
    [[ -d "${cell}" && ! -f "${cell}/record.json" ]] && { echo "removing unfinished ${cell}"; rm -rf "${cell}"; }
  done
  echo "$(date -u +%FT%TZ) ${clone} @ $(git -C "${clone}" rev-parse --short HEAD): ${sweep} ${options}"
  # shellcheck disable=SC2086  # the options are split into words on purpose
  (cd "${clone}" && MUJOCO_GL=egl OMP_NUM_THREADS=1 PYTHONPATH="${clone}" \
    "${venv}/bin/pbrl-bench" run --sweep "${sweep}" ${options} --quiet < /dev/null) \
    || echo "pinned_queue: ${sweep} ${options} ended with $?"
done 3< "${queue}"
echo "$(date -u +%FT%TZ) queue done"
