#!/usr/bin/env bash
# A short smoke run of the whole training path (2-3 minutes on 2 CPU cores): the smallest corpus both
# stages run on (4 speakers: 2 train x 3 sentences, 1 val, 1 test), stage 1 (phone head +
# memorizing) and stage 2 (style encoder), a few epochs each. Checks that everything works,
# not a model to use.
#   bash scripts/smoke_train.sh        # writes data/smoke and runs/smoke
set -euo pipefail
cd "$(dirname "$0")/.."
MT=.venv/bin/memorytalker
$MT data synth --preset smoke --out data/smoke --no-progress
$MT train --stage 1 --config configs/smoke.json --no-progress --overwrite
$MT train --stage 2 --config configs/smoke.json --no-progress --overwrite
echo "open it: .venv/bin/memorytalker-studio --checkpoint runs/smoke/stage2/best.safetensors" \
     "(Help > Checkpoint Info has its facts; so small a model moves the head implausibly)"
