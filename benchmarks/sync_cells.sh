#!/usr/bin/env bash
# Copy the finished cells of a sweep run elsewhere (e.g. a clone pinned at one commit) into this
# checkout, without checkpoints and model files:
#
#   benchmarks/sync_cells.sh [--missing] SRC_SWEEP_DIR DST_SWEEP_DIR
#
# A finished cell is one with a record.json. By default every finished cell and the sweep's plan
# (sweep.json) are copied over the destination's. With --missing only what the destination lacks is
# copied: the cells it has no record of, and sweep.json if it has none (pinned_queue.sh seeds a fresh
# clone this way with the cells committed here, so that they are never run again).
set -euo pipefail
missing=false
if [[ "${1:-}" == --missing ]]; then missing=true; shift; fi
[[ $# -eq 2 ]] || { echo "usage: sync_cells.sh [--missing] SRC_SWEEP_DIR DST_SWEEP_DIR" >&2; exit 2; }
src=$1 dst=$2
[[ -d "$src/cells" ]] || { echo "sync_cells: $src has no cells/ folder" >&2; exit 2; }
mkdir -p "$dst/cells"
if [[ -f "$src/sweep.json" ]] && { ! $missing || [[ ! -f "$dst/sweep.json" ]]; }; then
  cp "$src/sweep.json" "$dst/"
fi
for cell in "$src"/cells/*/; do
  name=$(basename "$cell")
  [ -f "$cell/record.json" ] || continue
  if $missing && [ -f "$dst/cells/$name/record.json" ]; then continue; fi
  mkdir -p "$dst/cells/$name"
  # An algorithm need not write a work folder (the third-party example writes none).
  if [ -d "$cell/work" ]; then
    mkdir -p "$dst/cells/$name/work"
    find "$cell/work" -maxdepth 1 -type f ! -name model.pt -exec cp {} "$dst/cells/$name/work/" \;
  fi
  cp "$cell/record.json" "$dst/cells/$name/"  # last: a copy cut short leaves no finished-looking cell
done
