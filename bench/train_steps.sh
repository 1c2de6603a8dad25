#!/usr/bin/env bash
# The LoRA steps of several variants on one GPU, in about the time of the slowest compile.
#
#   bench/train_steps.sh OUT_DIR [VARIANT ...]      (default: dense-openvla-7b cogvla-7b)
#
# A 7B step compiles for minutes, mostly in XLA's single-threaded passes. Phase 1 starts one
# bench.model process per variant at once, each compiling its step into JAX's persistent cache
# (bench.model --compile-cache); their step times ran side by side and go to OUT_DIR/compile-*.json
# for the compile times only. Phase 2 runs each variant alone, loading its step from the cache: its
# step time, samples/s, MFU and trace (--train-trace) go to OUT_DIR/train-VARIANT.json and
# OUT_DIR/trace-VARIANT/. Settings: batch 8, remat, XLA attention, Triton GEMMs off (docs/benchmarks.md
# says why); other XLA options in $XLA_ARGS (empty on a CPU), extra bench.model arguments in $BENCH_ARGS. Phase 1 must fit the device's memory for all
# variants at once (arrays are allocated as needed): about 35 + 22 GB for cogvla-7b and dense-openvla-7b.
set -euo pipefail
out=${1:?usage: bench/train_steps.sh OUT_DIR [VARIANT ...]}
shift
variants=("$@")
[ ${#variants[@]} -gt 0 ] || variants=(dense-openvla-7b cogvla-7b)
py=${PYTHON:-python}
cache=${COMPILE_CACHE:-$out/compile-cache}
mkdir -p "$out"
xla=${XLA_ARGS---xla xla_gpu_enable_triton_gemm=false}
# shellcheck disable=SC2086
args=(--batches "" --train-batch 8 --set remat=true $xla --compile-cache "$cache" ${BENCH_ARGS:-})
export XLA_PYTHON_CLIENT_PREALLOCATE=false
pids=()
for v in "${variants[@]}"; do
  "$py" -m bench.model --variants "$v" "${args[@]}" --train-iters 1 --out "$out/compile-$v.json" \
    > "$out/compile-$v.log" 2>&1 &
  pids+=($!)
done
failed=0
for pid in "${pids[@]}"; do wait "$pid" || failed=1; done
for v in "${variants[@]}"; do
  grep -E "compiled together|step at|Error" "$out/compile-$v.log" | sed "s/^/phase 1 $v: /" || true
done
[ "$failed" -eq 0 ] || { echo "phase 1 failed: see $out/compile-*.log" >&2; exit 1; }
for v in "${variants[@]}"; do
  "$py" -m bench.model --variants "$v" "${args[@]}" --train-iters 10 --train-trace "$out/trace-$v" \
    --out "$out/train-$v.json" > "$out/train-$v.log" 2>&1 || { echo "phase 2 $v failed: see $out/train-$v.log" >&2; exit 1; }
  grep -E "compiled together|step at|traced" "$out/train-$v.log" | sed "s/^/phase 2 $v: /" || true
done
