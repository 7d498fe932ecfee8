#!/usr/bin/env bash
# Copy the finished cells of a sweep run elsewhere (e.g. a clone pinned at one commit) into this
# checkout, without checkpoints and model files:  benchmarks/sync_cells.sh SRC_SWEEP_DIR DST_SWEEP_DIR
set -euo pipefail
src=$1 dst=$2
mkdir -p "$dst/cells"
cp "$src/sweep.json" "$dst/"
for cell in "$src"/cells/*/; do
  name=$(basename "$cell")
  [ -f "$cell/record.json" ] || continue
  mkdir -p "$dst/cells/$name"
  cp "$cell/record.json" "$dst/cells/$name/"
  # An algorithm need not write a work folder (the third-party example writes none).
  if [ -d "$cell/work" ]; then
    mkdir -p "$dst/cells/$name/work"
    find "$cell/work" -maxdepth 1 -type f ! -name model.pt -exec cp {} "$dst/cells/$name/work/" \;
  fi
done
