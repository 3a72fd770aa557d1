#!/usr/bin/env bash
# Every GPU measurement of the project in one call (the GPU machine is lent briefly):
#   source .whl/install.sh .whl && bash tools/gpu_session.sh "$OUT"
# Writes logs and raw results under OUT; tools/gpu_collect.sh (here) files them into results/.
set -u
out=${1:?usage: gpu_session.sh OUTDIR}
mkdir -p "$out"
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} GRIDRT_BACKEND=cuda
deadline=$(( $(date +%s) + ${GPU_SECONDS:-540} ))   # stay inside one call of the device tool
step() {  # step NAME SECONDS COMMAND...  (cut short where the deadline comes first)
  local name=$1 secs=$2; shift 2
  local left=$(( deadline - $(date +%s) ))
  [ "$left" -lt "$secs" ] && secs=$left
  [ "$secs" -le 5 ] && { echo "== $name skipped (no time left)"; return; }
  echo "== $name"
  local t0=$(date +%s)
  timeout "$secs" "$@" > "$out/$name.log" 2>&1; local rc=$?
  echo "   rc=$rc $(( $(date +%s) - t0 )) s"; tail -n 40 "$out/$name.log"
}
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$out/gpu.txt"; cat "$out/gpu.txt"
nproc > "$out/cpus.txt"
# in order of what matters most
step variants 60 python3 benchmarks/bench_variants.py --scene scenes/Pri_V.toml --frames 20 --save "$out/img"
step bench 120 python3 -m harness bench --backend cuda --json "$out/bench.json"
step hits 60 python3 benchmarks/bench_hits.py --backend cuda --scenes Bunny Dragon Buddha --json "$out/hits.json"
step grid_device 40 python3 benchmarks/bench_grid_device.py --backend cuda
step validate 120 python3 -m harness validate --backend cuda --width 256 --out "$out/validation"
for s in Bunny tree_glass; do
  step "images-$s" 30 python3 benchmarks/bench_variants.py --scene scenes/$s.toml --frames 2 --save "$out/img"
done
step tables 200 python3 -m harness tables --backend cuda --results "$out/results"
echo "== done"
