#!/usr/bin/env bash
# Run sweeps one after another, each from a clone pinned at the commit its grid uses.
#
#   benchmarks/pinned_queue.sh QUEUE [VENV]
#
# QUEUE has one sweep a line, "PIN SWEEP_FILE [OPTIONS]" ('#' starts a comment):
#   PIN         a commit of this checkout, or the path of an existing clone. A commit's clone is made once,
#               at $PINNED_DIR/<first 12 digits> ($PINNED_DIR defaults to ../pinned beside this checkout);
#   SWEEP_FILE  relative to the clone. A sweep file the pin lacks (a grid file added after it) is copied in
#               from this checkout, untracked, which leaves the records' git_dirty false;
#   OPTIONS     `pbrl-bench run` options, which win over the file's.
#
#   f4c9cab benchmarks/sweeps/walker_official_cpu.toml --seeds 0
#   d13ffeb benchmarks/sweeps/grid_button_press_cpu.toml --seeds 0
#
# A line "PIN exec OUTPUT COMMAND..." runs a benchmark script instead, in the clone with the same
# environment (the venv's bin first on PATH). OUTPUT is the file or folder the command writes, relative to
# the clone: a file that this checkout already has means the line is done and it is skipped; a folder is
# copied into the clone first (the command is expected to resume from it, as reward_robustness.py does);
# after the command, OUTPUT is copied into this checkout. A command that a session's end cuts short keeps
# its finished part in the clone only: copy it by hand before the session ends (cp -R CLONE/OUTPUT/. OUTPUT/).
#
#   f4c9cab exec benchmarks/results/agent_overhead_official.json python benchmarks/agent_overhead.py --out benchmarks/results/agent_overhead_official.json
#
# One seed a line runs each seed's algorithms side by side (rime and pebble of seed 0, then of seed 1, ...):
# a grid stopped half-way has paired seeds, and the cells compared share the machine alike. The runner
# merges the lines' cells into the sweep folder's one plan.
#
# Every line is checked before the first sweep starts (the pin, the clone, the sweep file and its `out`); a
# bad line stops the queue with one line naming it, and nothing has run. Then, for each line:
#   1. the folders of the sweep's unfinished cells in the clone (no record.json: killed with a session) are
#      kept where the pin's runner continues a killed cell from its checkpoint (RESUMES_KILLED_CELLS in
#      pbrl_envs/benchmark/cell.py), so a cell longer than a session finishes over several; at older pins
#      they are deleted, so that no runner reuses a killed attempt's work folder (f4c9cab appends to it;
#      later commits set it aside);
#   2. the sweep's cells finished in this checkout (the committed results) are copied into the clone, so
#      that a fresh clone never runs a finished cell again (the runner skips finished cells);
#   3. the sweep runs with the clone first on PYTHONPATH (its code, not the checkout's), one torch thread a
#      cell, MUJOCO_GL=egl, and the sweep file's workers;
#   4. its finished cells are copied into this checkout (benchmarks/sync_cells.sh), ready to commit.
# A queue started again therefore resumes where it stopped. Steps 2 and 4 apply to a relative `out` (an
# absolute one is the same folder for the clone and the checkout). VENV defaults to this checkout's .venv.
# Start it in the background and in the cells' own session:
#
#   nohup benchmarks/pinned_queue.sh benchmarks/sweeps/queue_open_grids.txt > queue.log 2>&1 &
set -euo pipefail
# The whole script is one block, which bash reads to its end before it runs any of it: a queue runs for
# hours, and bash reads a plain script as it goes, so an edit of this file meanwhile (a commit, a
# checkout) would make the running queue execute from the middle of a line of the new text.
{
queue=${1:?usage: pinned_queue.sh QUEUE [VENV]}
here=$(cd "$(dirname "$0")" && pwd)
checkout=$(cd "${here}/.." && pwd)
venv=${2:-${checkout}/.venv}
# absolute: the clones' paths are used from inside them (cd, then PYTHONPATH), where a relative one would
# name nothing and the venv's own code would run instead of the pin's
pinned_dir=$(realpath -m "${PINNED_DIR:-$(dirname "${checkout}")/pinned}")

die() { echo "pinned_queue: $*" >&2; exit 2; }
[[ -f "${queue}" ]] || die "no queue file ${queue}"
[[ -x "${venv}/bin/pbrl-bench" ]] || die "no ${venv}/bin/pbrl-bench (make .venv/.installed first, or pass VENV)"
# The runner is started as `python -m pbrl_envs.benchmark.cli`, not by the venv's pbrl-bench script: that
# script imports the entry point of the checkout's pyproject.toml (pbrl_envs.scripts since 3492803), which an
# older pin's code does not have; every pin has the module.

# The sweep file's text as the run will see it: the clone's (or the pin's) own, else this checkout's.
sweep_text() {  # PIN_DIR COMMIT SWEEP
  if [[ -f "$1/$3" ]]; then cat "$1/$3"
  elif [[ ! -d "$1" ]] && git -C "${checkout}" cat-file -e "$2:$3" 2>/dev/null; then git -C "${checkout}" show "$2:$3"
  elif [[ -f "${checkout}/$3" ]]; then cat "${checkout}/$3"
  else return 1; fi
}

# The sweep's folder: OPTIONS' --out if given, else the file's `out`.
sweep_out() {  # TEXT OPTIONS...
  local text=$1 out="" previous=""; shift
  for word in "$@"; do
    [[ "${previous}" == --out ]] && out=${word}
    [[ "${word}" == --out=* ]] && out=${word#--out=}
    previous=${word}
  done
  [[ -n "${out}" ]] && { echo "${out}"; return; }
  "${venv}/bin/python" -c 'import sys, tomllib; print(tomllib.loads(sys.stdin.read())["out"])' <<< "${text}"
}

# COMMAND run in the clone DIR with its code first on PYTHONPATH, the venv first on PATH, one thread.
# Whether a clone's runner continues a killed cell from its checkpoint (pbrl_envs.benchmark.cell says so).
resumes='import sys, pbrl_envs.benchmark.cell as c; sys.exit(not getattr(c, "RESUMES_KILLED_CELLS", False))'
# Whether a clone holds its commit's tracked files, by this checkout's rule for the records' git_dirty.
clean='import sys, pathlib, pbrl_envs.benchmark.cell as c
sys.exit(c.git_state(pathlib.Path(sys.argv[1]))["git_dirty"] is not False)'

in_clone() {  # DIR COMMAND...
  local dir=$1; shift
  (cd "${dir}" && MUJOCO_GL=egl OMP_NUM_THREADS=1 PYTHONPATH="${dir}" PATH="${venv}/bin:${PATH}" "$@" < /dev/null)
}

# An exec line: skipped if its OUTPUT file is here already; a folder is seeded into the clone; copied back.
run_exec() {  # DIR COMMIT OUTPUT COMMAND
  local dir=$1 commit=$2 output=$3 script=$4
  if [[ -f "${checkout}/${output}" ]]; then echo "done before: ${output}"; return; fi
  if [[ -d "${checkout}/${output}" ]]; then
    mkdir -p "${dir}/${output}" && cp -R "${checkout}/${output}/." "${dir}/${output}/"
  fi
  echo "$(date -u +%FT%TZ) ${dir} @ ${commit:0:12}: exec ${script}"
  in_clone "${dir}" bash -c "${script}" || echo "pinned_queue: exec ${script} ended with $?"
  if [[ -e "${dir}/${output}" ]]; then
    mkdir -p "$(dirname "${checkout}/${output}")"
    if [[ -d "${dir}/${output}" ]]; then
      mkdir -p "${checkout}/${output}" && cp -R "${dir}/${output}/." "${checkout}/${output}/"
    else
      cp "${dir}/${output}" "${checkout}/${output}"
    fi
  fi
}

lines=() dirs=() commits=() outs=()
number=0
while read -r pin sweep options <&3; do
  number=$((number + 1))
  [[ -z "${pin}" || "${pin}" == \#* ]] && continue
  where="${queue}:${number}"
  [[ -n "${sweep}" ]] || die "${where}: no sweep file after ${pin} (a line is PIN SWEEP_FILE [OPTIONS])"
  if [[ "${sweep}" == exec ]]; then
    read -r output script <<< "${options}"
    [[ -n "${script:-}" && "${output}" != /* ]] \
      || die "${where}: an exec line is PIN exec OUTPUT COMMAND (OUTPUT relative to the clone)"
  fi
  if [[ -d "${pin}" ]]; then
    [[ -d "${pin}/.git" ]] || die "${where}: ${pin} is a folder but not a clone"
    dir=$(cd "${pin}" && pwd) commit=$(git -C "${pin}" rev-parse HEAD)
  else
    commit=$(git -C "${checkout}" rev-parse --verify --quiet "${pin}^{commit}") \
      || die "${where}: ${pin} is neither a clone's folder nor a commit of ${checkout}"
    dir=${pinned_dir}/${commit:0:12}
  fi
  if [[ -d "${dir}" ]]; then
    [[ "$(git -C "${dir}" rev-parse HEAD)" == "${commit}" ]] || die "${where}: ${dir} is not at ${commit:0:12}"
    # the records' own rule (git_state: the sweep.json files every run rewrites do not count)
    "${venv}/bin/python" -c "${clean}" "${dir}" \
      || die "${where}: ${dir} has changed tracked files; its records would not be the commit's"
  fi
  if [[ "${sweep}" == exec ]]; then
    out=${output}
  else
    text=$(sweep_text "${dir}" "${commit}" "${sweep}") \
      || die "${where}: no ${sweep} at ${commit:0:12} nor in ${checkout}"
    # shellcheck disable=SC2086  # the options are split into words on purpose
    out=$(sweep_out "${text}" ${options}) || die "${where}: ${sweep} has no readable out"
  fi
  lines+=("${sweep} ${options}") dirs+=("${dir}") commits+=("${commit}") outs+=("${out}")
done 3< "${queue}"

for i in "${!lines[@]}"; do
  dir=${dirs[i]} commit=${commits[i]} out=${outs[i]} line=${lines[i]}
  sweep=${line%% *} options=${line#* }
  if [[ ! -d "${dir}" ]]; then
    echo "cloning ${checkout} at ${commit:0:12} into ${dir}"
    mkdir -p "$(dirname "${dir}")"
    git clone -q --no-checkout "${checkout}" "${dir}" && git -C "${dir}" checkout -q "${commit}"
  fi
  if [[ "${sweep}" == exec ]]; then
    run_exec "${dir}" "${commit}" "${out}" "${options#* }"
    continue
  fi
  if [[ ! -f "${dir}/${sweep}" ]]; then
    echo "copying ${sweep} from ${checkout} (not in ${commit:0:12}; untracked)"
    mkdir -p "$(dirname "${dir}/${sweep}")" && cp "${checkout}/${sweep}" "${dir}/${sweep}"
  fi
  [[ "${out}" == /* ]] && cells=${out} || cells=${dir}/${out}
  if in_clone "${dir}" "${venv}/bin/python" -c "${resumes}" 2>/dev/null; then
    echo "keeping unfinished cells: ${commit:0:12}'s runner continues them from their checkpoints"
  else
    for cell in "${cells}"/cells/*/; do
      [[ -d "${cell}" && ! -f "${cell}/record.json" ]] && { echo "removing unfinished ${cell}"; rm -rf "${cell}"; }
    done
  fi
  if [[ "${out}" != /* && -d "${checkout}/${out}/cells" ]]; then
    "${here}/sync_cells.sh" --missing "${checkout}/${out}" "${cells}"
  fi
  echo "$(date -u +%FT%TZ) ${dir} @ ${commit:0:12}: ${line}"
  # shellcheck disable=SC2086  # the options are split into words on purpose
  in_clone "${dir}" "${venv}/bin/python" -m pbrl_envs.benchmark.cli run --sweep "${sweep}" ${options} --quiet \
    || echo "pinned_queue: ${line} ended with $?"
  if [[ "${out}" != /* && -d "${cells}/cells" ]]; then
    "${here}/sync_cells.sh" "${cells}" "${checkout}/${out}"
  fi
done
echo "$(date -u +%FT%TZ) queue done"
exit
}
