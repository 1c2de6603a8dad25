# Sourced on the GPU machine in the second device call, in place of .gpu/b/install.sh (which
# ../shared/gpu/bundle.sh writes): the same install of mujoco, mujoco-mjx and warp-lang into
# /tmp/site, but unpacking with Python's zipfile, since the GPU image has no `unzip`.
# Before: ../shared/gpu/bundle.sh, then `pip download tensorboardX==2.6.5 --no-deps -d .gpu/a/wheels`
# (the trainer logs to TensorBoard; the GPU image lacks tensorboardX).
#   call 1: carry [".gpu/a"], mkdir -p /tmp/gpu-stage && cp -r .gpu/a/* /tmp/gpu-stage/
#   call 2: carry [".gpu/b"], source tools/gpu_install.sh && tools/gpu_reference.sh train ...
# Since checkpoints/small-spatial is tracked, .gpu/a and .gpu/b no longer fit a call beside the
# tracked tree: tools/gpu_repack.sh .gpu/src.tar makes .gpu/s1..sN; stage each into /tmp/gpu-stage
# (one call each, back to back), then source this from the last. The tensorboardX wheel then lies
# in /tmp/gpu-stage itself.
_b=${GPU_BUNDLE_B:-$PWD/.gpu/b}
if [[ ! -f /tmp/site/warp/bin/warp.so ]]; then
  if [[ -f /tmp/gpu-stage/warp_nobin.zip ]]; then
    # tools/gpu_repack.sh's layout: every piece staged into /tmp/gpu-stage by the calls before
    _n=$(ls /tmp/gpu-stage/warp.so.xz.p* 2>/dev/null | wc -l)
    [[ $_n -gt 0 && -f $(ls /tmp/gpu-stage/mujoco_mjx-*.whl 2>/dev/null | head -1) && -f $(ls /tmp/gpu-stage/mujoco-*.whl 2>/dev/null | head -1) ]] ||
      { echo "gpu_install.sh: /tmp/gpu-stage lacks pieces (stage every .gpu/sN folder of tools/gpu_repack.sh first)" >&2; return 1; }
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site /tmp/gpu-stage/*.whl || return 1
    python3 -m zipfile -e /tmp/gpu-stage/warp_nobin.zip /tmp/site || return 1
    cat /tmp/gpu-stage/warp.so.xz.p* | xz -d > /tmp/site/warp/bin/warp.so || { echo "gpu_install.sh: warp.so.xz pieces do not decompress (a .gpu/sN folder not staged?)" >&2; return 1; }
  else
    [[ -f /tmp/gpu-stage/warp.so.xz.aa ]] || { echo "gpu_install.sh: run call 1 first (stage .gpu/a into /tmp/gpu-stage)" >&2; return 1; }
    [[ -f $_b/warp_nobin.zip ]] || { echo "gpu_install.sh: $_b/warp_nobin.zip missing (carry .gpu/b in this call)" >&2; return 1; }
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site /tmp/gpu-stage/*.whl || return 1
    python3 -m zipfile -e "$_b/warp_nobin.zip" /tmp/site || return 1
    cat /tmp/gpu-stage/warp.so.xz.aa "$_b"/warp.so.xz.a[b-z] | xz -d > /tmp/site/warp/bin/warp.so || return 1
  fi
fi
# the Warp kernel and XLA caches that tools/gpu_learn.sh brought back from an earlier machine, staged beside the wheels
for _c in warp-cache xla-cache; do
  if [[ -f /tmp/gpu-stage/$_c.tar.xz && ! -f /tmp/gpu-stage/.$_c.restored ]]; then
    mkdir -p ~/.cache && xz -dc "/tmp/gpu-stage/$_c.tar.xz" | tar xf - -C ~/.cache && touch "/tmp/gpu-stage/.$_c.restored" \
      && echo "gpu_install.sh: $_c restored into ~/.cache"
  fi
done
export PYTHONPATH=$PWD:/tmp/site${PYTHONPATH:+:$PYTHONPATH} MJX_WARP_ENABLED=true PYTHONUNBUFFERED=1
python3 -c "import mujoco, warp, mujoco.mjx as mjx; print('gpu stack:', mujoco.__version__, warp.__version__)" || return 1
# the trainer logs to TensorBoard: tensorboardX, staged with the wheels of call 1
python3 -c "import tensorboardX" 2>/dev/null || python3 -m pip install -q --no-index --no-deps --target /tmp/site /tmp/gpu-stage/wheels/*.whl
nvidia-smi -L
