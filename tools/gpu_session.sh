#!/usr/bin/env bash
# Every GPU measurement of the project in one call (the GPU machine is lent briefly):
#   source .whl/install.sh .whl && bash tools/gpu_session.sh "$OUT"
# (build .whl with `shared/gpu/wheelhouse.sh .whl flip-evaluator==1.7` and validate and tables record
# mean FLIP too: the GPU machine has no OpenImageIO; set GRIDRT_COMMIT=<hash of the tree sent> and every
# record names the commit it was measured at: the copy there has no .git; step `cluster` needs dask and
# distributed there: WITH_DEPS=1 shared/gpu/wheelhouse.sh .whl dask==2026.8.0 distributed==2026.8.0 tqdm==4.70.1)
# Everything lands in OUT/gpu.tar.gz (the device tool returns few files): logs, raw JSON and
# results/ as the harness wrote it there. GPU_ONLY names the steps to run (default: all but tables;
# add `tables` to measure them with the time left, or give them a call of their own:
# GPU_SECONDS=580 GPU_ONLY=tables). Unpack it here with
#   tar -xzf gpu.tar.gz -C /tmp/gpu && cp -r /tmp/gpu/results/runs/* results/runs/ &&
#   python -m harness tables --tables-only
set -u
out=${1:?usage: gpu_session.sh OUTDIR}
work=$(mktemp -d)
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} GRIDRT_BACKEND=cuda
deadline=$(( $(date +%s) + ${GPU_SECONDS:-520} ))   # stay inside one call of the device tool
only=" ${GPU_ONLY:-probe probe-gridrt bench structures variants resources hits skip tests tiles wavefront records count validate backends defects groundtruth grid_device cluster query query_arrays memory} "
step() {  # step NAME SECONDS COMMAND...  (cut short where the deadline comes first); returns its status
  local name=$1 secs=$2; shift 2
  case "$only" in *" $name "*) ;; *) return 0 ;; esac
  local left=$(( deadline - $(date +%s) ))
  [ "$left" -lt "$secs" ] && secs=$left
  [ "$secs" -le 5 ] && { echo "== $name skipped (no time left)"; return 0; }
  echo "== $name"
  local t0=$(date +%s)
  timeout "$secs" "$@" > "$work/$name.log" 2>&1; local rc=$?
  echo "   rc=$rc $(( $(date +%s) - t0 )) s"; tail -n 30 "$work/$name.log"
  return $rc
}
paper_scenes=$(for s in Pri_I Pri_II Pri_III Pri_IV Pri_V Dist_I Dist_II Dist_III Alexandra Bunny Dragon Buddha; do
  printf 'scenes/%s.toml ' "$s"; done)
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$work/gpu.txt"
nproc > "$work/cpus.txt"
(command -v ncu nsys; ncu --version) > "$work/profilers.txt" 2>&1
# in order of what matters most
# Can frames that read hardware textures be frozen? If gridrt's own check fails, texture variants
# are traced anew for the rest of the session (and the logs say so).
step probe 90 python3 tools/probe_texture_freeze.py --backend cuda
if ! step probe-gridrt 90 python3 tools/probe_texture_freeze.py --backend cuda --gridrt Pri_V; then
  echo "   texture frames not frozen in this session: GRIDRT_FREEZE_CUDA_TEXTURES=0"
  export GRIDRT_FREEZE_CUDA_TEXTURES=0
fi
# every variant on every paper scene at the paper's resolution: frame against kernel time
step variants 150 python3 benchmarks/bench_variants.py --scene $paper_scenes --frames 20 --json "$work/variants.json"
step bench 200 python3 -m harness bench --backend cuda --variant gpu --frames 10 --json "$work/bench.json"
# HitQuery: frozen wall per call against kernel time for 1.2M rays on the device (target <= 1.2x),
# watertight against moller; then CUDA arrays in and out (Dr.Jit, DLPack, __cuda_array_interface__)
step query 60 python3 benchmarks/bench_query.py --backend cuda --out "$work/query.cuda.txt"
step query_arrays 30 python3 tools/check_query_cuda.py --out "$work/query_arrays.cuda.txt"
# each acceleration structure (gridrt.structures) beside OptiX on the paper and stress scenes, in turn:
# build ms, MiB, closest-hit Mrays/s, Whitted fps (gpu variant, frozen) -> structures/tables/structures.*.cuda.*
step structures 210 python3 -m harness structures --backend cuda --scale 1 --frames 10 --results "$work/structures"
# what limits the kernels: registers and spills from the driver, the PTX's instruction mix
step resources 60 python3 tools/kernel_resources.py --scene Pri_V Bunny Dragon --variant gpu gpu-ml gpu-ii
step hits 90 python3 benchmarks/bench_hits.py --backend cuda --scenes Bunny Dragon Buddha --grid scene auto 256 \
  --skip both --json "$work/hits.json"
step skip 80 python3 benchmarks/bench_traversal.py --backend cuda --frames 10
# the kernel levers of issue 12, each on against off in one run: two triangle tests per iteration,
# primary rays in 4-row strips against row order
step tests 80 python3 benchmarks/bench_traversal.py --backend cuda --variant gpu --knob tests --frames 10
step tiles 60 python3 benchmarks/bench_traversal.py --backend cuda --variant gpu --knob tiles --frames 10
step compact 80 python3 benchmarks/bench_traversal.py --backend cuda --variant gpu --knob compact --frames 10
# issue 21 on the card: the ray list in one kernel, compacted, binned by origin cell and octant, both
# (frozen on CUDA; on LLVM the last is not); one triangle record per reference and Woop's records
step wavefront 75 python3 benchmarks/bench_wavefront.py --backend cuda --variant gpu --scale 1 --frames 10 \
  --scene Pri_V Dist_I Bunny --out "$work/wavefront.cuda.txt"
step records 75 python3 benchmarks/bench_records.py --backend cuda --scale 1 --frames 10 --woop \
  --scene Pri_V Bunny Dragon --out "$work/records.cuda.txt"
step count 20 python3 benchmarks/count_work.py --backend cuda --grid 80 auto
step validate 120 python3 -m harness validate --backend cuda --width 256 --out "$work/validation"
step backends 60 python3 -m harness backends save --backend cuda --out "$work/backends"
# the gate's settings on the card: defects injected into gridrt against Mitsuba's reference at 96 px
# and at 160 px spp 2, and every variant against Mitsuba's stock direct / path on the ground-truth copies
step defects 60 python3 -m harness defects --backend cuda --out "$work/gate-defects.cuda.txt"
step groundtruth 60 python3 -m harness groundtruth --backend cuda --out "$work/groundtruth"
# device builds (Dr.Jit) of the uniform grid, the two-level grid and the kd-tree beside their numpy
# builds, interleaved, on the Dragon and the Bunny; each checked array for array against numpy ("identical")
step grid_device 90 python3 benchmarks/bench_grid_device.py --backend cuda
# a small ablation in-process, through `--cluster local` (one worker per card), in-process again:
# same keys and images, fps within the serial runs' noise (needs dask and distributed in .whl)
step cluster 150 python3 tools/cluster_check.py --backend cuda --out "$work/cluster" --json "$work/cluster.json"
# the memory budget on the card (gridrt.memory), and a frame past it refused in one line (exit 2)
step memory 30 sh -c 'python3 -c "from gridrt import memory; print(memory.budget(\"cuda\"))";
  python3 -m gridrt.cli render scenes/Pri_I.toml -o "$0/big.png" --width 20000 --height 20000 --backend cuda;
  echo "render rc=$?"' "$work"
# tables last: it stops starting measurements in time to write what it has (the next run resumes)
step tables 560 python3 -m harness tables --backend cuda --force --no-progress \
  --max-seconds $(( deadline - $(date +%s) - 60 ))
cp -r results "$work/results"
# Full-size images stay behind (the device tool returns files of at most 16 MiB): logs, JSON,
# tables and the small images of `harness backends save` travel.
(cd "$work" && find . -name '*.log' -o -name '*.json' -o -name '*.txt' -o -name '*.md' -o -name '*.csv' -o -name '*.png' -o -name '*.npz' \
   | grep -v '/img/' | tar -czf "$out/gpu.tar.gz" -T -)
echo "== done"
