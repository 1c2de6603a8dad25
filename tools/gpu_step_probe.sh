#!/usr/bin/env bash
# Where small's training step spends its time on one GPU, and what two cheap changes buy: the
# trainer's own full-parameter step (bench.model) at batch BATCH, in named settings, each timed and
# traced alone (bench.profile's phase / component / kind summary), after all were compiled at
# once into one persistent cache (as bench/train_steps.sh does):
#   [SETTINGS="xla cudnn"] tools/gpu_step_probe.sh [BATCH [CONFIG]]   (default 256 small, every setting;
#   results in $OUT, or ./runs/step-probe)
# Settings (each a name and its bench.model arguments):
#   xla        the trainer's step as it runs today (attention_impl auto -> XLA's attention in training)
#   cudnn      train.attention=cudnn: cuDNN's fused attention in the forward and the backward
#   autotune0  XLA's GEMM autotuning off (xla_gpu_autotune_level=0): what it costs and buys in compile time
# Output: step-probe.json (one row per setting: step ms, samples/s, MFU, compile s, the profile's
# busy ms by phase / component / kind), step-probe.txt (the same as a table) and
# step-probe-traces.tar (the traces, for python -m bench.profile --from).
# The device's run returns 8 files at most; this writes 3.
set -uo pipefail
batch=${1:-256} config=${2:-small}
out=${OUT:-runs/step-probe}
mkdir -p "$out"
work=$(mktemp -d)
export XLA_PYTHON_CLIENT_PREALLOCATE=false
py=${PYTHON:-python3}
read -r -a names <<< "${SETTINGS:-xla cudnn autotune0}"   # SETTINGS="xla cudnn": a subset, in this order
declare -A extra=([xla]="" [cudnn]="--set train.attention=cudnn" [autotune0]="--xla xla_gpu_autotune_level=0")
common=(--variants "$config" --batches "" --train-batch "$batch" --set train.mode=full --compile-cache "$work/cache")
t0=$(date +%s)
pids=()
for n in "${names[@]}"; do
  # shellcheck disable=SC2086
  "$py" -m bench.model "${common[@]}" ${extra[$n]} --train-iters 1 --out "$work/compile-$n.json" > "$work/compile-$n.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; done
echo "phase 1 (all compiled at once): $(( $(date +%s) - t0 )) s"
for n in "${names[@]}"; do
  grep -E "compiled together|step at|Error|failed" "$work/compile-$n.log" | sed "s/^/compile $n: /"
done
for n in "${names[@]}"; do
  # shellcheck disable=SC2086
  "$py" -m bench.model "${common[@]}" ${extra[$n]} --train-iters 20 --train-trace "$work/trace-$n" \
    --out "$work/step-$n.json" > "$work/step-$n.log" 2>&1 || echo "$n: bench.model failed (see below)"
  grep -E "step at|traced|Error" "$work/step-$n.log" | sed "s/^/$n: /"
  tail -3 "$work/step-$n.log" | grep -i error | sed "s/^/$n: /"
  # a partial result after each setting, so that a cut-off call still reports
  "$py" - "$work" "$out" "$batch" "${names[@]}" <<'EOF'
import json, os, sys
work, out, batch, names = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
rows = []
for n in names:
    row = {"setting": n, "batch": batch}
    for phase in ("compile", "step"):
        p = os.path.join(work, f"{phase}-{n}.json")
        if os.path.exists(p):
            r = json.load(open(p))["rows"][0]
            row[f"{phase}_device"] = r.get("device")
            if phase == "compile":
                row["compile_s_side_by_side"] = r.get("train_compile_s")
            else:
                row.update({k: r.get(k) for k in ("train_step_ms", "train_samples_per_s", "train_mfu", "train_attention_impl",
                                                  "train_program_memory_gb", "train_loss_finite", "train_profile")})
    rows.append(row)
tmp = os.path.join(out, "step-probe.json.tmp")
json.dump({"bench": "step-probe", "rows": rows}, open(tmp, "w"), indent=1)
os.replace(tmp, os.path.join(out, "step-probe.json"))
lines = ["setting | step ms | samples/s | MFU | busy ms | forward | backward | update | by kind"]
for r in rows:
    pr = r.get("train_profile") or {}
    ph = pr.get("by_phase_ms") or {}
    lines.append(f"{r['setting']} | {r.get('train_step_ms')} | {r.get('train_samples_per_s')} | {r.get('train_mfu')} | "
                 f"{pr.get('kernel_busy_ms_per_call')} | {ph.get('forward')} | {ph.get('backward')} | {ph.get('update')} | "
                 f"{pr.get('by_kind_ms')}")
open(os.path.join(out, "step-probe.txt"), "w").write("\n".join(lines) + "\n")
EOF
done
cat "$out/step-probe.txt"
tar cf "$out/step-probe-traces.tar" -C "$work" $(cd "$work" && ls -d trace-* step-*.log compile-*.log 2>/dev/null)
ls -la "$out"
