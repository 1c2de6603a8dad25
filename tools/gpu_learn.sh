#!/usr/bin/env bash
# Device calls for a from-scratch learning run (issue "Policies that learn"), in two stages that
# each fit one call, on the same warm machine:
#   train:  SUITE expert demonstrations in memory from *training* initial states (EPISODES per
#           task, 128x128) -> CONFIG trained from scratch for STEPS at batch BATCH into
#           $LEARN/run (kept on the warm machine); the logs, metrics and run.json into $OUT
#   eval:   the newest checkpoint on all 50 *evaluation* initial states of every task of SUITE
#           (cogvla eval, no videos), the report into $OUT, and the checkpoint exported in bf16 as
#           parameters, tarred and split into $OUT/ckpt.tar.part-* (at most 8 files come back)
# Since checkpoints/small-spatial is tracked, the install takes one call per folder of
# tools/gpu_repack.sh .gpu/src.tar (three at 20 MB of tracked files; make the tarball without the
# checkpoint, which travels in the tree anyway: git archive HEAD -o .gpu/src.tar -- . ':(exclude)checkpoints'),
# each staging its folder into
# /tmp/gpu-stage, the last one also installing and running:
#   cp -r .gpu/s3/* /tmp/gpu-stage/ && mkdir -p /tmp/src && tar xf /tmp/gpu-stage/src.tar -C /tmp/src \
#     && cd /tmp/src && source tools/gpu_install.sh && tools/gpu_learn.sh train ...
# Budget on a fresh machine (H200, 2026-12-21): Warp compiles its CUDA kernels for 268 s during the
# first rollouts (the train stage returns it, and XLA's cache, as warp-cache.tar.xz and xla-cache.tar.xz when they fit), XLA
# compiles small's training step for 67-113 s, then 0.039-0.071 s a step at batch 64 (0.126 s at batch 256,
# the default since the shipped run; small's preset also brings lr 5e-4 and train.ema_decay=0.999).
# Run 6 (H200, 2026-12-24): rollouts and Warp's compile 359 s (no cache staged; the step's 235.6 s compile
# behind them), then cuDNN attention at 90.6 ms a step at batch 256. Since then the train stage passes
# train.time_budget_s, so STEPS is a cap and the cosine ends when the stage's time does, e.g.
#   SETS="train.log_every=10 train.attention=cudnn" KEEP=4 CKPT_EVERY=1500 TRACE=1000:5 WAIT=560 \
#     tools/gpu_learn.sh bg 875 small spatial 50 30000 256
# with Warp's cache (.gpu/s4/warp-cache.tar.xz) staged into /tmp/gpu-stage in a call before the install.
# Run 7 (H200, 2026-12-24, 81.8% on spatial) was that with `bg 700` and KEEP=3 CKPT_EVERY=2000, then
#   WAIT=150 tools/gpu_learn.sh wait; SELECT=val WEIGHTS="ema raw" EXPORT=best tools/gpu_learn.sh curve spatial
# (it ran WEIGHTS=ema and scored the raw weights by hand: they won on the validation split).
# Run 10 (H100, 2026-12-25, shipped: 85.4% on spatial; a fresh machine, no cache staged, 1,192 s of device time in all):
#   SETS="train.log_every=10 train.attention=cudnn" KEEP=3 CKPT_EVERY=1500 DEMO_NOISE=0.5 DEMO_NOISE_EVERY=16 WAIT=520 \
#     tools/gpu_learn.sh bg 880 small spatial 50 30000 256
#   WAIT=420 tools/gpu_learn.sh wait; SELECT=val WEIGHTS="ema raw" EXPORT=best tools/gpu_learn.sh curve spatial
# Usage (after the install of tools/gpu_install.sh):
#   source tools/gpu_install.sh && tools/gpu_learn.sh train [SECONDS [CONFIG [SUITE [EPISODES [STEPS [BATCH]]]]]]
#   source tools/gpu_install.sh && tools/gpu_learn.sh eval [SUITE]
#   tools/gpu_learn.sh curve [SUITE]   (every kept checkpoint: KEEP=N [CKPT_EVERY=S] on the train call;
#           WEIGHTS="ema raw" scores both of a run trained with SETS="train.ema_decay=0.999";
#           EXPORT=best exports the best of them as the eval stage exports the newest)
#   tools/gpu_learn.sh bg [SECONDS ...]; tools/gpu_learn.sh wait   (train in the background for longer
#           than one call: bg starts it and waits WAIT seconds, each later `wait` call waits again)
#   tools/gpu_learn.sh score SUITE CKPT NAME   (any checkpoint in the tree, e.g. the shipped
#           checkpoints/small-spatial, on the same card as a new run: a same-card baseline into
#           $OUT/NAME-eval.json)
#   tools/gpu_learn.sh resume [SECONDS [CONFIG [SUITE [EPISODES [STEPS [BATCH]]]]]]  (a later call on the
#           same warm machine: the demonstrations are rolled out again from the same training states,
#           and training continues from the newest checkpoint in $LEARN/run)
# The train stage stops itself after SECONDS (default 500): the trainer checkpoints the step it
# reached on that SIGINT (and every 500 steps), so the newest one is evaluated even when the steps
# do not fit one call. Before the first step nothing is saved: on 2026-12-22 Warp's kernel compile
# took 230 s on one fresh H200 (104 s on another), and SECONDS=450 ran out during XLA's compile of
# the step. On a fresh machine without a staged warp-cache.tar.xz, give train SECONDS=520 and plan
# a resume call after it (the demonstrations then take about 35 s, the step's compile comes from
# XLA's persistent cache only if the first call finished compiling).
set -u
# LEARN=/tmp/learn-b: a second run beside the first on the same card, its run, reports and background
# stage under $LEARN and $LEARN-out (default /tmp/learn). Two at once, each started with
# XLA_PYTHON_CLIENT_MEM_FRACTION=0.4 so that both fit, take turns on the card: on an H100 (run 9,
# 2026-12-25) each ran at 239 ms a step, together 8.4 steps/s against 9.4 for one run alone, so
# each gets about half the steps of a run alone in the same time. `wait` returns a named run's
# stage files as one $OUT/<name>-stage.tar, and each run's `curve` goes to OUT=$OUT/<name> (8 files a call in all).
export LEARN=${LEARN:-/tmp/learn}
[[ $LEARN == /tmp/?* && $LEARN != *[[:space:]]* ]] || { echo "gpu_learn.sh: LEARN must be a folder under /tmp, got '$LEARN'" >&2; exit 2; }
[[ -n ${OUT:-} ]] && mkdir -p "$OUT"
case ${1:-train} in
train|resume)
  config=${3:-small} suite=${4:-spatial} resume=()
  if [[ $1 == resume ]]; then
    [[ -d $LEARN/run/checkpoints ]] || { echo "gpu_learn.sh resume: no run in $LEARN/run (the machine was given back?)" >&2; exit 1; }
    resume=(--resume)
  else
    rm -rf $LEARN && mkdir -p $LEARN
  fi
  echo "$config $suite" > $LEARN/what
  # SETS="train.ema_decay=0.999 train.seed=1": more --set overrides (a resume call must repeat them)
  sets=(); for kv in ${SETS:-}; do sets+=(--set "$kv"); done
  t0=$(date +%s.%N)
  # the trainer's time budget (train.time_budget_s): SECONDS less BUDGET_MARGIN (default 45 s: the
  # interpreter's start and imports before the budget's clock starts, the summary after), so that the
  # cosine schedule ends when the time does, STEPS being at most; BUDGET_MARGIN=off: none, the
  # schedule is STEPS long and SECONDS' SIGINT stops it wherever it is (runs 5 and 6: at 2/3)
  budget=(); [[ ${BUDGET_MARGIN:-45} == off ]] || budget=(--set train.time_budget_s=$(( ${2:-500} - ${BUDGET_MARGIN:-45} )))
  # TRACE=FIRST:N: the loop's steps FIRST+1..FIRST+N traced (cogvla train --trace-steps), returned as
  # train-trace.tar (python -m bench.profile --from its trace/ folder)
  tracing=(); [[ -n ${TRACE:-} ]] && tracing=(--trace-steps "$TRACE")
  # DEMO_NOISE=0.2: DART noise on the experts' executed actions (cogvla train --demo-noise: that share
  # of the experts' largest step in each arm dimension); the labels stay the experts' own actions
  # DEMO_NOISE_EVERY=16: that noise on every 16th step only, and only the chunks that saw none trained on
  noise=(); [[ -n ${DEMO_NOISE:-} ]] && noise=(--demo-noise "$DEMO_NOISE")
  [[ -n ${DEMO_NOISE_EVERY:-} ]] && noise+=(--demo-noise-every "$DEMO_NOISE_EVERY")
  timeout -s INT "${2:-500}" python3 -m cli train --config "$config" --in-memory "$suite" \
    --episodes-per-task "${5:-50}" --resolution 128 --steps "${6:-4500}" --batch-size "${7:-256}" --out $LEARN/run \
    --set train.keep="${KEEP:-1}" --set train.ckpt_every="${CKPT_EVERY:-500}" "${budget[@]}" "${tracing[@]}" "${noise[@]}" "${sets[@]}" "${resume[@]}" \
    --json > "$OUT/train-summary.json" 2> "$OUT/train.log"
  rc=$?; t1=$(date +%s.%N)
  tr '\r' '\n' < "$OUT/train.log" | grep -E "expert rollouts|rendering|train:" | awk 'NR%25==1' > "$OUT/train-progress.txt"
  echo "train rc=$rc total $(python3 -c "print(round($t1-$t0,1))") s (expert rollouts + rendering + training)"
  # the stage's wall time for bench/learn.py (python -m bench.learn --train <this call's folder>)
  python3 -c "import json;json.dump({'stage':'$1','rc':$rc,'wall_s':round($t1-$t0,1),'config':'$config','suite':'$suite'},open('$OUT/stage.json','w'))"
  grep -v "^Module" "$OUT/train.log" | tr '\r' '\n' | grep -v "train:" | tail -6
  cp $LEARN/run/metrics.jsonl $LEARN/run/run.json "$OUT/" 2>/dev/null; ls $LEARN/run/checkpoints
  [[ -d $LEARN/run/trace ]] && tar cf "$OUT/train-trace.tar" -C $LEARN/run trace
  python3 -c "import json;s=json.load(open('$OUT/train-summary.json'));print({k:s.get(k) for k in ('wall_s','compile_s','first_loss','final_loss','device','steps')})" 2>/dev/null
  tail -1 "$OUT/metrics.jsonl" 2>/dev/null
  # Warp compiles its CUDA kernels once per fresh machine (268 s on an H200 on 2026-12-21, more
  # than the demonstrations), and XLA the training step once per program (67-113 s): bring both
  # caches back, for tools/gpu_repack.sh to carry next time (gpu_install.sh unpacks a staged
  # warp-cache.tar.xz and xla-cache.tar.xz into ~/.cache; XLA's hits only for the same config, steps and batch)
  for d in warp cogvla/xla; do
    [[ -d ~/.cache/$d ]] || continue
    f=${d##*/}-cache.tar.xz
    # one staged by gpu_install.sh is not returned again (the call's files are 8 at most)
    [[ -f /tmp/gpu-stage/.${f%.tar.xz}.restored ]] && continue
    tar cf - -C ~/.cache "$d" | xz -1 -T0 > "$LEARN/$f"
    sz=$(stat -c %s "$LEARN/$f"); echo "$f: $sz bytes"
    # a returned file may have 16 MiB (16,777,216 bytes); Warp's cache was 15,898,528 bytes on an H200
    (( sz < 16000000 )) && cp "$LEARN/$f" "$OUT/" || echo "$f: $sz bytes, over the 16 MB a returned file may have: not returned"
  done
  ;;
eval)
  suite=${2:-spatial}
  t0=$(date +%s)
  python3 -m cli eval --ckpt $LEARN/run --suites "$suite" --episodes-per-task 50 --out $LEARN/eval \
    --no-videos --quiet --json > "$OUT/eval.json" 2> $LEARN/eval.log
  echo "eval rc=$? $(( $(date +%s) - t0 )) s"; grep -v "^Module" $LEARN/eval.log | tail -3
  grep -v "^Module" $LEARN/eval.log | tail -40 > "$OUT/eval-log-tail.txt"; cp $LEARN/eval/results.md "$OUT/" 2>/dev/null
  python3 -c "import json;r=json.load(open('$OUT/eval.json'));print(r['success_rate'],r['ci95'],r['wall_s'],r['policy'],[round(t['success_rate'],2) for t in r['suites']['$suite']['tasks']])"
  # the newest checkpoint as a parameter checkpoint, in pieces under the 16 MiB a returned file may have
  rm -rf $LEARN/export && python3 -m cli export --ckpt $LEARN/run --dtype bfloat16 --out $LEARN/export > /dev/null \
    && tar cf - -C $LEARN export | split -b 15M - "$OUT/ckpt.tar.part-" && ls -la "$OUT"
  ;;
curve)
  # every kept checkpoint of the run (train with KEEP=4 CKPT_EVERY=2000, say) on the 500 evaluation
  # episodes, one eval-<step>.json each: where along its schedule a run is best (about 45 s each on
  # an H100). The train stage's own files make the 8 a call may return, so this is its own call
  # WEIGHTS="ema raw": score each checkpoint's moving average and its raw weights (train.ema_decay),
  # into eval-<step>-<weights>.json; default "auto", into eval-<step>.json
  # SELECT=val: choose on the validation split instead (VAL_EPISODES per task, default 20, into
  # val-<tag>.json; no demonstration starts from those states), then score only the chosen one on
  # the evaluation states (EVAL=all: every one, the choice still made on val), so that the score of
  # the checkpoint chosen carries no selection bias (EVAL_EPISODES, default 50: fewer only for a smoke run)
  suite=${2:-spatial}
  score_one() {  # split tag step weights episodes
    local t0; t0=$(date +%s)
    local name=$1-$2
    python3 -m cli eval --ckpt $LEARN/run --step "$3" --weights "$4" --suites "$suite" --split "$1" --episodes-per-task "$5" \
      --out "$LEARN/$name" --no-videos --quiet --json > "$OUT/$name.json" 2> "$LEARN/$name.log"
    echo "step $3, weights $4, split $1: eval rc=$? $(( $(date +%s) - t0 )) s"
    python3 -c "import json;r=json.load(open('$OUT/$name.json'));print(r['success_rate'],r['ci95'],[round(t['success_rate'],2) for t in r['suites']['$suite']['tasks']])"
  }
  select=${SELECT:-eval}
  [[ $select == eval || $select == val ]] || { echo "gpu_learn.sh curve: SELECT must be eval or val, got $select" >&2; exit 2; }
  for step in $(ls $LEARN/run/checkpoints | grep -E '^[0-9]+$' | sort -n); do
    for w in ${WEIGHTS:-auto}; do
      tag=$step; [[ $w == auto ]] || tag=$step-$w
      if [[ $select == val ]]; then
        score_one val "$tag" "$step" "$w" "${VAL_EPISODES:-20}"
        [[ ${EVAL:-chosen} == all ]] && score_one eval "$tag" "$step" "$w" "${EVAL_EPISODES:-50}"
      else
        score_one eval "$tag" "$step" "$w" "${EVAL_EPISODES:-50}"
      fi
    done
  done
  # the best of them by the SELECT split (ties: the later step)
  read -r bstep bw < <(python3 -c "
import glob, json, re
def rate(f):
    try: return json.load(open(f))['success_rate']
    except (OSError, ValueError, KeyError): return -1.0
def key(f):
    m = re.search(r'-(\d+)(?:-(ema|raw))?\.json$', f); return (rate(f), int(m.group(1)), f, m.group(2) or 'auto')
_, step, _, weights = max(key(f) for f in glob.glob('$OUT/$select-*.json')); print(step, weights)")
  btag=$bstep; [[ $bw == auto ]] || btag=$bstep-$bw
  echo "chosen on the $select split: step $bstep, weights $bw"
  [[ $select == val && ! -f $OUT/eval-$btag.json ]] && score_one eval "$btag" "$bstep" "$bw" "${EVAL_EPISODES:-50}"
  # a call returns 8 files at most: with WEIGHTS="ema raw" and KEEP=3 the validation reports alone
  # are six, so they travel as one tarball (val-reports.tar) beside the export's pieces
  if [[ $select == val ]] && (( $(ls "$OUT"/val-*.json | wc -l) > 3 )); then
    tar cf "$OUT/val-reports.tar" -C "$OUT" $(cd "$OUT" && ls val-*.json) && rm "$OUT"/val-*.json
  fi
  # EXPORT=best: that checkpoint (and weights) as a bf16 parameter checkpoint, in pieces under the
  # 16 MiB a returned file may have, as the eval stage does for the newest
  if [[ ${EXPORT:-} == best ]]; then
    echo "export: step $bstep, weights $bw"
    rm -rf $LEARN/export && python3 -m cli export --ckpt $LEARN/run --step "$bstep" --weights "$bw" --dtype bfloat16 \
      --out $LEARN/export > /dev/null && tar cf - -C $LEARN export | split -b 15M - "$OUT/ckpt.tar.part-" && ls -la "$OUT"
  fi
  ;;
score)
  suite=${2:?gpu_learn.sh score SUITE CKPT NAME} ckpt=${3:?gpu_learn.sh score SUITE CKPT NAME} name=${4:?gpu_learn.sh score SUITE CKPT NAME}
  t0=$(date +%s)
  python3 -m cli eval --ckpt "$ckpt" --suites "$suite" --episodes-per-task 50 --out "$LEARN/score-$name" \
    --no-videos --quiet --json > "$OUT/$name-eval.json" 2> "$LEARN/score-$name.log"
  echo "score $name rc=$? $(( $(date +%s) - t0 )) s"; grep -v "^Module" "$LEARN/score-$name.log" | tail -3
  python3 -c "import json;r=json.load(open('$OUT/$name-eval.json'));print(r['success_rate'],r['ci95'],r['wall_s'],[round(t['success_rate'],2) for t in r['suites']['$suite']['tasks']])"
  ;;
bg|wait)
  # bg: the train stage (same arguments) in a process session of its own, so that it outlives this
  # call: a device machine ends a call's processes when it returns, except those of a new session.
  # It runs on until its SECONDS are up, with no resume and no second rollout of the demonstrations,
  # while later `wait` calls on the same warm machine (each within 30 s of the one before) follow it.
  # Its files go to $LEARN-out; each call copies them into its $OUT.
  # wait: until that stage ends or WAIT seconds (default 540) pass.
  if [[ $1 == bg ]]; then
    shift; rm -rf $LEARN-out && mkdir -p $LEARN-out
    OUT=$LEARN-out setsid bash -c 'echo $$ > $LEARN-out/pid; exec "$0" train "$@"' "$0" "$@" \
      > $LEARN-out/stage.log 2>&1 < /dev/null &
    sleep 2; echo "gpu_learn.sh bg: train stage started, pid $(cat $LEARN-out/pid)"
  fi
  [[ -f $LEARN-out/pid ]] || { echo "gpu_learn.sh wait: no background stage (bg first, on this warm machine)" >&2; exit 1; }
  deadline=$(( $(date +%s) + ${WAIT:-540} ))
  while kill -0 "$(cat $LEARN-out/pid)" 2> /dev/null && (( $(date +%s) < deadline )); do sleep 5; done
  if kill -0 "$(cat $LEARN-out/pid)" 2> /dev/null; then echo "gpu_learn.sh wait: still training"; else echo "gpu_learn.sh wait: the train stage ended"; cat $LEARN-out/stage.log; fi
  tr '\r' '\n' < $LEARN-out/train.log 2> /dev/null | grep -E "expert rollouts|rendering|train:|compil" | tail -4
  files=(); for f in "$LEARN"-out/*; do [[ $f == *xla-cache.tar.xz || $f == */pid ]] || files+=("${f##*/}"); done
  if [[ $LEARN == /tmp/learn ]]; then
    for f in "${files[@]}"; do cp "$LEARN-out/$f" "$OUT/"; done
  else
    tar cf "$OUT/${LEARN##*/}-stage.tar" -C "$LEARN-out" "${files[@]}"
  fi
  ;;
plan)
  # plan PROBE_JSON [SECONDS [PREP_S]]: the schedule that fits a train stage of SECONDS (default 875)
  # on this card, from tools/gpu_step_probe.sh's step times: prints "STEPS CKPT_EVERY ATTENTION".
  # PREP_S (default 230): what the stage spends before its first step on a fresh machine (Warp's
  # kernel compile and the demonstrations, 104-268 s of compile on H200s, with XLA's compile of the
  # step beside them), plus the checkpoints. cuDNN's attention is taken where its step is at least
  # 8% faster than XLA's with a finite loss, and tests/test_gpu.py's cuDNN checks pass on this card.
  probe=${2:?gpu_learn.sh plan PROBE_JSON [SECONDS [PREP_S]]}
  read -r xla_ms cudnn_ms < <(python3 -c "
import json
rows = {r['setting']: r for r in json.load(open('$probe'))['rows']}
ms = lambda n: rows.get(n, {}).get('train_step_ms') if rows.get(n, {}).get('train_loss_finite') else None
print(ms('xla') or 'none', ms('cudnn') or 'none')")
  [[ $xla_ms == none ]] && { echo "gpu_learn.sh plan: $probe has no finite XLA step time" >&2; exit 1; }
  att=xla ms=$xla_ms
  if [[ $cudnn_ms != none ]] && python3 -c "import sys; sys.exit(0 if $cudnn_ms < 0.92 * $xla_ms else 1)"; then
    if COGVLA_SKIP_SIM_ROLLOUTS=1 python3 -m pytest -q -p no:cacheprovider tests/test_gpu.py -k cudnn > /tmp/learn-plan-pytest.log 2>&1; then
      att=cudnn ms=$cudnn_ms
    else
      echo "gpu_learn.sh plan: cuDNN's step is faster ($cudnn_ms ms against $xla_ms) but tests/test_gpu.py -k cudnn failed:" >&2
      tail -5 /tmp/learn-plan-pytest.log >&2
    fi
  fi
  # the trainer's step runs about 5% slower than the probe's (its loader and logging beside it)
  python3 -c "
s = int(((${3:-875}) - (${4:-230})) / (1.05 * $ms / 1000) // 300 * 300)
print(s, s // 3, '$att')"
  ;;
*) echo "gpu_learn.sh: unknown stage '$1' (train, resume, bg, wait, eval, curve, score or plan)" >&2; exit 2 ;;
esac
