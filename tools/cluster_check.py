"""A small ablation sweep in this process, through `--cluster local`, and in this process again; the
cluster's records must equal the serial ones (same keys, same images bit for bit, same untimed
figures) and its fps lie within the serial runs' run-to-run noise.

    python tools/cluster_check.py [--backend cuda|llvm] [--workers N] [--out DIR] [--json FILE]

Prints per configuration the fps of the three runs, cluster / serial and serial / serial, and a
verdict; exit status 1 when a key, an image or an untimed figure differs. "Within noise": the
cluster's fps differs from the first serial run's by no more than the two serial runs differ
from each other, or by 5 %, whichever is larger (per configuration).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
from harness.cluster import untimed  # noqa: E402
SWEEP = ["--scene", "Pri_V", "--grid", "2", "8", "auto", "--variant", "gpu", "gpu-ii", "--max-depth", "1",
         "--spp", "1", "--scale", "2", "--warmup", "2", "--frames", "10", "--no-progress"]


def records(results: str) -> dict[str, dict]:
    runs = os.path.join(results, "runs")
    out = {}
    for slug in sorted(os.listdir(runs)):
        folder = os.path.join(runs, slug)
        for name in sorted(os.listdir(folder)):
            if name.endswith(".json"):
                with open(os.path.join(folder, name)) as f:
                    out[name[:-5]] = json.load(f)
    return out


def sweep(results: str, backend: str, extra=()) -> dict[str, dict]:
    cmd = [sys.executable, "-m", "harness", "ablate", *SWEEP, "--backend", backend, "--results", results, *extra]
    print("$", " ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, cwd=REPO, check=True)
    return records(results)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", choices=("cuda", "llvm"), default="cuda")
    ap.add_argument("--workers", type=int, help="cluster workers (default: one per GPU, or per core on LLVM)")
    ap.add_argument("--out", help="results folders go here (default: a temporary folder)")
    ap.add_argument("--json", help="write the comparison here")
    args = ap.parse_args(argv)
    out = args.out or tempfile.mkdtemp(prefix="cluster_check.")
    workers = ["--workers", str(args.workers)] if args.workers else []
    a = sweep(os.path.join(out, "serial1"), args.backend)
    c = sweep(os.path.join(out, "cluster"), args.backend, ["--cluster", "local", *workers])
    b = sweep(os.path.join(out, "serial2"), args.backend)
    problems = []
    if sorted(a) != sorted(c):
        problems.append(f"keys differ: serial only {sorted(set(a) - set(c))}, cluster only {sorted(set(c) - set(a))}")
    rows = []
    for key in sorted(set(a) & set(c) & set(b)):
        ra, rc, rb = a[key], c[key], b[key]
        if ra["figures"].get("image_sha256") != rc["figures"].get("image_sha256"):
            problems.append(f"{key}: image differs")
        elif untimed(ra) != untimed(rc):
            problems.append(f"{key}: untimed figures differ")
        fa, fc, fb = (r["figures"]["fps"] for r in (ra, rc, rb))
        noise = abs(math.log(fb / fa))
        dev = abs(math.log(fc / fa))
        rows.append({"key": key, "fps_serial1": fa, "fps_cluster": fc, "fps_serial2": fb, "cluster_over_serial": fc / fa,
                     "serial2_over_serial1": fb / fa, "within_noise": dev <= max(noise, math.log(1.05)),
                     "card": (rc["platform"].get("gpus") or [{}])[0].get("name") or rc["platform"]["cpu"]})
    print(f"{'configuration':<72} {'serial1':>8} {'cluster':>8} {'serial2':>8} {'c/s1':>6} {'s2/s1':>6}  noise")
    for r in rows:
        print(f"{r['key'][:72]:<72} {r['fps_serial1']:8.1f} {r['fps_cluster']:8.1f} {r['fps_serial2']:8.1f} "
              f"{r['cluster_over_serial']:6.3f} {r['serial2_over_serial1']:6.3f}  "
              f"{'within' if r['within_noise'] else 'OUTSIDE'}")
    print(f"{len(rows)} configurations; cluster worker's card: {rows[0]['card'] if rows else '-'}")
    print("\n".join(problems) or "records equal: same keys, same images bit for bit, same untimed figures")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "problems": problems}, f, indent=1)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
