#!/usr/bin/env bash
# A short smoke run of the whole training path (2-3 minutes on 2 CPU cores): the smallest corpus both
# stages run on (4 speakers: 2 train x 3 sentences, 1 val, 1 test), stage 1 (phone head +
# memorizing) and stage 2 (style encoder), a few epochs each. Checks that everything works,
# not a model to use. Writes only into OUT (default: $TMPDIR/memorytalker-smoke), never into the
# checkout: OUT/data (the corpus and its feature cache) and OUT/runs/stage1, OUT/runs/stage2.
#   bash scripts/smoke_train.sh [OUT]
set -euo pipefail
OUT=${1:-${TMPDIR:-/tmp}/memorytalker-smoke}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
cd "$(dirname "$0")/.."
MT=.venv/bin/memorytalker
step() { local name=$1 t0=$SECONDS; shift; "$@"; echo "smoke: $name $((SECONDS - t0)) s" >&2; }
step corpus $MT data synth --preset smoke --out "$OUT/data" --no-progress --overwrite
step "stage 1" $MT train --stage 1 --config configs/smoke.json --data "$OUT/data" --out "$OUT/runs" --no-progress --overwrite
step "stage 2" $MT train --stage 2 --config configs/smoke.json --data "$OUT/data" --out "$OUT/runs" --no-progress --overwrite
echo "open it: .venv/bin/memorytalker-studio --checkpoint $OUT/runs/stage2/best.safetensors" \
     "(Help > Checkpoint Info has its facts; so small a model moves the head implausibly)"
