#!/usr/bin/env python3
"""Benchmark: ``advgfx.py batch`` on 1 and 2 local workers against a shell loop that calls the CLI
once per file, on the same manifest, in one run.

The jobs cycle through five families (Catmull-Clark to .obj, invariants to .ply, curvature,
ambient occlusion and fracture to .blend) on tori of a few sizes. Wall times include everything a
user waits for: the loop's bpy start-up per file, the batch's cluster start and warm-up.

    python scripts/bench_batch.py [--jobs 100] [--rounds 3] [--loop-rounds 1]

Each figure is the best of its rounds, the 1- and 2-worker runs taking turns.

Needs bpy and dask.distributed importable by this Python (as for the batch runner).
"""

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

import meshes  # noqa: E402
from objio import write_obj  # noqa: E402

CLI = ROOT / "scripts" / "advgfx.py"
FAMILIES = [  # (op, args, output suffix)
    ("subdivide", ["--scheme", "catmull-clark", "--levels", "3"], ".obj"),
    ("invariants", [], ".ply"),
    ("curvature", [], ".blend"),
    ("bake-ao", ["--samples", "64"], ".blend"),
    ("fracture", ["--cells", "20"], ".blend"),
]


def make_jobs(folder, n):
    """``n`` jobs on ``n`` distinct input files; returns the manifest's path."""
    (folder / "in").mkdir()
    jobs = []
    for i in range(n):
        V, o, c = meshes.torus(16 + 4 * (i % 4), 8 + 2 * (i % 3), R=2.0 + 0.01 * i)
        src = folder / "in" / f"torus{i:03d}.obj"
        write_obj(src, V, o, c)
        op, args, ext = FAMILIES[i % len(FAMILIES)]
        jobs.append({"id": f"{i:03d}", "op": op, "args": args, "input": f"in/{src.name}",
                     "output": f"OUT/{src.stem}_{op}{ext}"})
    return jobs


def run_loop(folder, jobs, out):
    """One CLI process per job, from a shell script: ``python advgfx.py op args in -o out``."""
    (folder / out).mkdir()
    lines = ["set -e", f"cd {shlex.quote(str(folder))}"]
    for job in jobs:
        words = [sys.executable, str(CLI), job["op"], *job["args"], job["input"],
                 "-o", job["output"].replace("OUT/", f"{out}/")]
        lines.append(" ".join(map(shlex.quote, words)) + " > /dev/null 2>&1")
    script = folder / f"{out}.sh"
    script.write_text("\n".join(lines) + "\n")
    start = time.perf_counter()
    subprocess.run(["bash", str(script)], check=True)
    return time.perf_counter() - start


def run_batch(folder, jobs, out, workers):
    (folder / out).mkdir()
    manifest = folder / f"{out}.jsonl"
    manifest.write_text("".join(json.dumps({**j, "output": j["output"].replace("OUT/", f"{out}/")}) + "\n"
                                for j in jobs))
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, str(CLI), "batch", str(manifest), "--workers", str(workers),
                           "-o", str(folder / f"{out}_results.jsonl")],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"batch with {workers} workers failed:\n{proc.stderr[-2000:]}")
    results = [json.loads(line) for line in (folder / f"{out}_results.jsonl").read_text().splitlines()]
    # the jobs' own span: first start to last end, cluster start-up and warm-up left out
    span = max(r["started"] + r["job_time_s"] for r in results) - min(r["started"] for r in results)
    # CPU the jobs got per second of their span: ~N on N free cores, less when the machine's
    # other work takes its share
    return wall, span, sum(r["job_cpu_s"] for r in results) / span


def _spin(seconds):
    """CPU seconds a busy loop got in ``seconds`` of wall time."""
    start, cpu = time.time(), time.process_time()
    while time.time() - start < seconds:
        pass
    return time.process_time() - cpu


def session_cores(processes=2, seconds=3.0):
    """Cores ``processes`` busy processes of this session get together right now.

    Linux's autogroup scheduler gives each session (here: the shell that runs this benchmark, its
    batch workers included) a fair share of the machine; while other sessions keep the cores busy
    that share is about one core, however many workers the batch starts."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(processes) as pool:
        return sum(pool.map(_spin, [seconds] * processes)) / seconds


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--jobs", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=3,
                        help="best of R interleaved rounds of the batch runs (a shared machine)")
    parser.add_argument("--loop-rounds", type=int, default=1, help="rounds of the (slow) shell loop")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        folder = Path(tmp)
        jobs = make_jobs(folder, args.jobs)
        walls = {"loop": [], "1 worker": [], "2 workers": []}
        spans = {"1 worker": [], "2 workers": []}
        cores = {"1 worker": [], "2 workers": []}
        for r in range(args.rounds):  # interleaved, so a busy spell on the machine hits both
            for name, workers in (("1 worker", 1), ("2 workers", 2)):
                wall, span, used = run_batch(folder, jobs, f"b{workers}_{r}", workers)
                walls[name].append(wall)
                spans[name].append(span)
                cores[name].append(used)
            if r < args.loop_rounds:
                walls["loop"].append(run_loop(folder, jobs, f"loop_{r}"))
            print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.1f} s" for k, v in walls.items()) +
                  ", spans " + ", ".join(f"{k} {v[-1]:.1f} s ({cores[k][-1]:.2f} cores)"
                                         for k, v in spans.items()), file=sys.stderr)
        share = session_cores()
    best = {k: min(v) for k, v in walls.items()}
    n = args.jobs
    print(f"{n} jobs ({', '.join(f[0] for f in FAMILIES)} in turn); best of {args.rounds} rounds "
          f"(loop: {args.loop_rounds}):\n")
    span = {k: min(v) for k, v in spans.items()}
    best_round = {k: min(range(len(v)), key=v.__getitem__) for k, v in spans.items()}
    used = {k: cores[k][best_round[k]] for k in cores}
    print(f"Two busy processes of this session got {share:.2f} cores together at the end of the run "
          f"(2.00 on an idle 2-core machine).\n")
    print("| runner | wall (s) | jobs/s | / shell loop | / 1 worker | jobs' span (s) | jobs/s in it | / 1 worker | cores used |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in ("loop", "1 worker", "2 workers"):
        label = "shell loop, one CLI call per file" if name == "loop" else f"batch, {name}"
        steady = (f"{span[name]:.1f} | {n / span[name]:.2f} | {span['1 worker'] / span[name]:.2f}x"
                  f" | {used[name]:.2f}" if name in span else "– | – | – | –")
        print(f"| {label} | {best[name]:.1f} | {n / best[name]:.2f} | {best['loop'] / best[name]:.2f}x"
              f" | {best['1 worker'] / best[name]:.2f}x | {steady} |")


if __name__ == "__main__":
    main()
