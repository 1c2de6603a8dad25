#!/usr/bin/env bash
# Device calls for the README's GPU reference run, in two stages so that each fits one call:
#   train:  spatial expert demos in memory (20 initial states per task, 128x128) -> tiny trained
#           3000 steps at batch 64, into /tmp/ref/run (kept on the warm machine) and logs into $OUT
#   eval:   all 500 spatial episodes of that run (cogvla eval) into $OUT/eval, then the scripted
#           expert through cogvla eval on every suite into $OUT/experts, within the time left
# `cogvla demo --preset gpu-reference` runs the same three stages in one command.
# Usage (after the two-call install of tools/gpu_install.sh, with .gpu/a/wheels staged in call 1):
#   source tools/gpu_install.sh && tools/gpu_reference.sh train [SECONDS [EPISODES_PER_TASK [STEPS]]]
#   (then, on the same warm machine, the eval stage)
# The train stage stops itself after SECONDS (default 520), so that its logs and its newest
# checkpoint (one every 250 steps) come back even when the steps (default 3000) do not fit one call.
#   source tools/gpu_install.sh && tools/gpu_reference.sh eval [SECONDS_FOR_EXPERTS]
set -u
case ${1:-train} in
train)
  rm -rf /tmp/ref && mkdir -p /tmp/ref
  t0=$(date +%s.%N)
  timeout -s INT "${2:-520}" python3 -m cli train --config tiny --in-memory spatial --episodes-per-task "${3:-20}" \
    --resolution 128 --steps "${4:-3000}" --batch-size 64 --out /tmp/ref/run --set train.keep=1 --set train.ckpt_every=250 \
    --json > "$OUT/train-summary.json" 2> "$OUT/train.log"
  rc=$?; t1=$(date +%s.%N)
  tr '\r' '\n' < "$OUT/train.log" | grep -E "expert rollouts|rendering|train:" | awk 'NR%25==1' > "$OUT/train-progress.txt"
  echo "train rc=$rc total $(python3 -c "print(round($t1-$t0,1))") s (expert rollouts + rendering + training)"
  grep -v "^Module" "$OUT/train.log" | tail -4
  python3 -m cli plot-train /tmp/ref/run --out "$OUT/loss.png" 2>&1 | tail -1
  cp /tmp/ref/run/metrics.jsonl /tmp/ref/run/run.json "$OUT/" 2>/dev/null; ls /tmp/ref/run/checkpoints
  python3 -c "import json;s=json.load(open('$OUT/train-summary.json'));print({k:s[k] for k in ('wall_s','compile_s','first_loss','final_loss','device')}, 'rollouts+render ~', round($t1-$t0-s['wall_s'],1),'s')"
  ;;
eval)
  t0=$(date +%s)
  python3 -m cli eval --ckpt /tmp/ref/run --suites spatial --episodes-per-task 50 --out "$OUT/eval" \
    --quiet --json > "$OUT/eval.json" 2> "$OUT/eval.log"
  echo "eval rc=$? $(( $(date +%s) - t0 )) s"; grep -v "^Module" "$OUT/eval.log" | tail -3
  python3 -c "import json;r=json.load(open('$OUT/eval.json'));print(r['success_rate'],r['ci95'],r['wall_s'],r['policy_latency'],[round(t['success_rate'],2) for t in r['suites']['spatial']['tasks']])"
  end=$(( $(date +%s) + ${2:-0} ))
  for suite in spatial object goal long; do      # one suite per report, so a cut-off run keeps the finished ones
    left=$(( end - $(date +%s) ))
    (( left > 45 )) || break
    t0=$(date +%s)
    timeout "$left" python3 -m cli eval --policy expert --suites $suite --episodes-per-task 50 \
      --out "$OUT/experts-$suite" --quiet --json --no-videos > "$OUT/experts-$suite.json" 2> "$OUT/experts-$suite.log"
    echo "experts $suite rc=$? $(( $(date +%s) - t0 )) s"
    python3 -c "import json;r=json.load(open('$OUT/experts-$suite.json'));v=r['suites']['$suite'];print(v['success_rate'],r['wall_s'],[round(t['success_rate'],2) for t in v['tasks']])" 2>/dev/null || grep -v "^Module" "$OUT/experts-$suite.log" | tail -3
  done
  ;;
esac
