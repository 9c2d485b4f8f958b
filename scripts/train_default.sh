#!/usr/bin/env bash
# Reproduce the bundled default checkpoint and its model card from scratch (2 CPU cores):
# corpus, both stages, the ablation rows, the eval table (intervals, oracle, sweep), the
# real-speech proxies and the model card.
#   bash scripts/train_default.sh            # about 45 min on a quiet 2-core machine
# Writes data/synth (the corpus; the feature cache goes to ~/.cache/memorytalker/features), runs/ (checkpoints, logs, runs/table.{md,json},
# runs/proxies.{md,json}, runs/real_speech_{auto,off}.{md,json} when ../shared/real-speech is there, runs/timing.json); copies the default to
# assets/checkpoints/default.safetensors and rewrites assets/checkpoints/MODEL_CARD.md.
set -euo pipefail
cd "$(dirname "$0")/.."
MT=.venv/bin/memorytalker
PY=.venv/bin/python
mkdir -p runs
start=$(date +%s)
load_start=$(cut -d' ' -f1-3 /proc/loadavg)
step() {  # step NAME COMMAND...: run it; append "NAME wall user sys" (seconds) to runs/timing.txt
  local TIMEFORMAT="$1 %R %U %S"
  shift
  { time "$@" 2>&3 ; } 3>&2 2>> runs/timing.txt
}
: > runs/timing.txt
rm -rf runs/default runs/no_memory runs/motion_head_release
step corpus $MT data synth --out data/synth --seed 0 --no-progress
step stage1 $MT train --stage 1 --config configs/default.json --no-progress
step stage2 $MT train --stage 2 --config configs/default.json --no-progress
# ablation rows, trained by the same code (stage 1 only)
step no_memory $MT train --stage 1 --config configs/default.json --out runs/no_memory \
  --set model.no_memory=true --set model.memory_skip=false --set model.text_dropout=0.0 --set stage1.scale_augment=0.0 \
  --no-progress
# the release's way of training the keys: a 32-slot head trained by the motion losses, and
# L_align as the release computes it (KL(K_txt.detach() || V_m), summed over frames)
step motion_head_release $MT train --stage 1 --config configs/default.json --out runs/motion_head_release \
  --set model.head=motion --set model.n_slots=32 --set model.key_kappa=null --set stage1.align=release --no-progress
step eval $MT eval --data data/synth --split test --no-progress \
  --checkpoint runs/no_memory/stage1/best.safetensors --name "no memory" \
  --checkpoint runs/motion_head_release/stage1/best.safetensors --name "+ stage 1 (motion-trained head, release L_align)" \
  --checkpoint runs/default/stage1/best.safetensors --name "+ stage 1 (phone head)" \
  --checkpoint runs/default/stage2/best.safetensors --name "+ stage 2 (default)" \
  --oracle --sweep 0,0.5,1,1.5,2,2.5,3 --closure-row --markdown runs/table.md --json runs/table.json
step proxies $PY scripts/real_speech_proxies.py --proxy-set --checkpoint runs/default/stage2/best.safetensors \
  --markdown runs/proxies.md --json runs/proxies.json
# the real human recordings of the development set, with and without the closure step
if compgen -G "../shared/real-speech/*.wav" > /dev/null; then
  for mode in auto off; do
    step "real_speech_$mode" $PY scripts/real_speech_proxies.py ../shared/real-speech/*.wav --closure $mode \
      --checkpoint runs/default/stage2/best.safetensors --markdown runs/real_speech_$mode.md --json runs/real_speech_$mode.json
  done
fi
mkdir -p assets/checkpoints
cp runs/default/stage2/best.safetensors assets/checkpoints/default.safetensors
$PY - "$start" "$load_start" <<'EOF'
import json, sys, time
steps = {}
for line in open("runs/timing.txt"):
    name, wall, user, sys_ = line.split()
    steps[name] = {"wall_s": float(wall), "cpu_s": float(user) + float(sys_)}
end_load = open("/proc/loadavg").read().split()[:3]
json.dump({"total_wall_s": time.time() - float(sys.argv[1]),
           "total_cpu_s": sum(v["cpu_s"] for v in steps.values()), "steps": steps,
           "load_average_start": sys.argv[2].split(), "load_average_end": end_load, "cpus": 2},
          open("runs/timing.json", "w"), indent=1)
EOF
$PY scripts/model_card.py runs/table.md > assets/checkpoints/MODEL_CARD.md
echo "done in $(( $(date +%s) - start )) s (load average at start: $load_start)"
