# Sourced on the GPU machine in the second device call, in place of .gpu/b/install.sh (which
# ../shared/gpu/bundle.sh writes): the same install of mujoco, mujoco-mjx and warp-lang into
# /tmp/site, but unpacking with Python's zipfile, since the GPU image has no `unzip`.
# Before: ../shared/gpu/bundle.sh, then `pip download tensorboardX==2.6.5 --no-deps -d .gpu/a/wheels`
# (the trainer logs to TensorBoard; the GPU image lacks tensorboardX).
#   call 1: carry [".gpu/a"], mkdir -p /tmp/gpu-stage && cp -r .gpu/a/* /tmp/gpu-stage/
#   call 2: carry [".gpu/b"], source tools/gpu_install.sh && tools/gpu_reference.sh train ...
_b=${GPU_BUNDLE_B:-$PWD/.gpu/b}
if [[ ! -f /tmp/site/warp/bin/warp.so ]]; then
  [[ -f /tmp/gpu-stage/warp.so.xz.aa ]] || { echo "gpu_install.sh: run call 1 first (stage .gpu/a into /tmp/gpu-stage)" >&2; return 1; }
  [[ -f $_b/warp_nobin.zip ]] || { echo "gpu_install.sh: $_b/warp_nobin.zip missing (carry .gpu/b in this call)" >&2; return 1; }
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site /tmp/gpu-stage/*.whl || return 1
  python3 -m zipfile -e "$_b/warp_nobin.zip" /tmp/site || return 1
  cat /tmp/gpu-stage/warp.so.xz.aa "$_b"/warp.so.xz.a[b-z] | xz -d > /tmp/site/warp/bin/warp.so || return 1
fi
export PYTHONPATH=$PWD:/tmp/site${PYTHONPATH:+:$PYTHONPATH} MJX_WARP_ENABLED=true PYTHONUNBUFFERED=1
python3 -c "import mujoco, warp, mujoco.mjx as mjx; print('gpu stack:', mujoco.__version__, warp.__version__)" || return 1
# the trainer logs to TensorBoard: tensorboardX, staged with the wheels of call 1
python3 -c "import tensorboardX" 2>/dev/null || python3 -m pip install -q --no-index --no-deps --target /tmp/site /tmp/gpu-stage/wheels/*.whl
nvidia-smi -L
