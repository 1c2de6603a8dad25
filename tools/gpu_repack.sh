#!/usr/bin/env bash
# Repack the simulation stack that ../shared/gpu/bundle.sh writes (.gpu/a and .gpu/b, about 58 MB
# each) into folders .gpu/s1, .gpu/s2, ... that each travel in one device call beside the tracked
# tree. Every call sends the tracked files too (64 MiB in all per call), and since
# checkpoints/small-spatial (18 MB) is tracked, .gpu/a and .gpu/b no longer fit.
#   tools/gpu_repack.sh [EXTRA_FILE ...]    # extra files (e.g. .gpu/src.tar) go into the last folder
# Then one device call per folder, back to back on the warm machine:
#   call k (k < n): carry [".gpu/sk"], mkdir -p /tmp/gpu-stage && cp -r .gpu/sk/* /tmp/gpu-stage/
#   call n: carry [".gpu/sn"], cp -r .gpu/sn/* /tmp/gpu-stage/ && source tools/gpu_install.sh && ...
# gpu_install.sh then installs from /tmp/gpu-stage alone. The xz stream of warp.so is cut into
# pieces small enough to pack, and the pieces reassemble to the same bytes (checked here).
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
for f in .gpu/a/warp.so.xz.aa .gpu/b/warp.so.xz.ab .gpu/b/warp_nobin.zip; do
  [[ -f $f ]] || { echo "gpu_repack.sh: $f is missing: run ../shared/gpu/bundle.sh first" >&2; exit 1; }
done
ls .gpu/a/wheels/tensorboard[Xx]-*.whl > /dev/null 2>&1 || {
  echo "gpu_repack.sh: .gpu/a/wheels holds no tensorboardX wheel: .venv/bin/pip download tensorboardX==2.6.5 --no-deps -d .gpu/a/wheels" >&2; exit 1; }
tracked=$(git ls-files -z | xargs -0 stat -c %s | awk '{s += $1} END {print s + 0}')
limit=$((64 * 1024 * 1024))
margin=$((1024 * 1024))          # untracked-but-not-ignored files, and directory entries
cap=$((limit - tracked - margin))
piece=$((cap / 2 - 256 * 1024))
(( piece > 4 * 1024 * 1024 )) || { echo "gpu_repack.sh: the tracked files ($tracked bytes) leave too little of a call's 64 MiB" >&2; exit 1; }
tmp=$(mktemp -d) && trap 'rm -rf "$tmp"' EXIT
cat .gpu/a/warp.so.xz.aa .gpu/b/warp.so.xz.a[b-z] > "$tmp/warp.so.xz"
mkdir "$tmp/items" && split -b "$piece" -d -a 2 "$tmp/warp.so.xz" "$tmp/items/warp.so.xz.p"
cp .gpu/a/*.whl .gpu/a/wheels/*.whl .gpu/b/warp_nobin.zip "$tmp/items/"
cat "$tmp"/items/warp.so.xz.p* | cmp - "$tmp/warp.so.xz"
rm -rf .gpu/s[0-9]*
# first fit, largest first, into as few folders as the cap allows; extra files into the last one
python3 - "$tmp/items" "$cap" "$@" <<'EOF'
import os, shutil, sys
items, cap, extra = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
files = sorted(((os.path.getsize(os.path.join(items, f)), f) for f in os.listdir(items)), reverse=True)
extra_size = sum(os.path.getsize(e) for e in extra)
bins = []
for size, name in files:
    if size > cap:
        sys.exit(f"gpu_repack.sh: {name} ({size} bytes) is larger than a call's room ({cap} bytes)")
    for b in bins:
        if b[0] + size <= cap:
            b[0] += size; b[1].append(name); break
    else:
        bins.append([size, [name]])
if bins[-1][0] + extra_size > cap:
    bins.append([0, []])
bins[-1][0] += extra_size
for i, (size, names) in enumerate(bins, 1):
    d = f".gpu/s{i}"
    os.makedirs(d)
    for n in names:
        shutil.move(os.path.join(items, n), os.path.join(d, n))
    for e in (extra if i == len(bins) else []):
        shutil.copy(e, os.path.join(d, os.path.basename(e)))
    print(f"{d}: {size / 2**20:.1f} MiB ({', '.join(names + [os.path.basename(e) for e in extra] * (i == len(bins)))})")
print(f"{len(bins)} device calls; each has {cap / 2**20:.1f} MiB beside the tracked tree")
EOF
