"""``advgfx.py batch`` on local Dask clusters (127.0.0.1 only): the same outputs as one process
running the jobs one after another, a worker killed mid-job, resume, a job that keeps crashing its
worker, a glob manifest sent to a running scheduler."""

import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import meshes
from objio import write_obj

pytestmark = [
    pytest.mark.bpy,
    pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                       reason="dask.distributed is not importable (only the batch runner needs it)"),
]

CLI = Path(__file__).resolve().parents[1] / "scripts" / "advgfx.py"
FAULTS = Path(__file__).resolve().parent / "batch_faults.py"
TIMEOUT = 150
OPS = [  # (op, args, output suffix): 5 ops x 8 inputs = the 40 jobs
    ("subdivide", ["--scheme", "catmull-clark", "--levels", "2"], ".obj"),
    ("invariants", [], ".ply"),
    ("curvature", [], ".blend"),
    ("bake-ao", ["--samples", "32", "--seed", "1"], ".blend"),
    ("fracture", ["--cells", "6", "--seed", "3"], ".blend"),
]
SLOW = "subdivide-3"  # level 4 instead of 2: the job whose worker is killed before its output lands
BATCH_FIELDS = {"job", "status", "attempt", "worker", "output", "reason", "job_time_s", "job_cpu_s", "started"}


def manifest(path, jobs):
    path.write_text("".join(json.dumps(job) + "\n" for job in jobs))
    return path


def batch(*args, faults=None, cwd=None, wait=True):
    env = dict(os.environ)
    if faults:
        env["DASK_DISTRIBUTED__WORKER__PRELOAD"] = json.dumps([str(FAULTS)])
        env["ADVGFX_TEST_FAULTS"] = json.dumps(faults)
    cmd = [sys.executable, str(CLI), "batch", *map(str, args)]
    if not wait:  # its own session: the test can end the run, its workers included
        return subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT)
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    return proc.returncode, lines, proc.stderr


def read_results(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def blend_data(path):
    """Every object's name, type, matrix and every mesh attribute's values, read back with bpy:
    .blend files are compared by content (two CLI runs already differ in ~100 bytes of runtime
    pointers: the GLOB block and ListBase headers)."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False, use_scripts=False)
    widths = {"FLOAT": ("value", 1), "INT": ("value", 1), "BOOLEAN": ("value", 1),
              "INT8": ("value", 1), "FLOAT_VECTOR": ("vector", 3), "FLOAT2": ("vector", 2),
              "FLOAT_COLOR": ("color", 4), "BYTE_COLOR": ("color", 4), "INT32_2D": ("value", 2)}
    data = {}
    for obj in sorted(bpy.data.objects, key=lambda o: o.name):
        entry = [obj.type, np.array(obj.matrix_world).tobytes()]
        if obj.type == "MESH":
            for attr in sorted(obj.data.attributes, key=lambda a: a.name):
                key, width = widths.get(attr.data_type, (None, 0))
                values = np.zeros(len(attr.data) * width)
                if key:
                    attr.data.foreach_get(key, values)
                entry.append((attr.name, attr.domain, attr.data_type, values.tobytes()))
        data[obj.name] = entry
    return data


def same_output(path, reference):
    if Path(reference).suffix == ".blend":
        return blend_data(path) == blend_data(reference)
    return Path(path).read_bytes() == Path(reference).read_bytes()


def without_times(report):
    """A report without the batch's fields and the timings (``time_s``, ``compute_s``, ...)."""
    return {k: v for k, v in report.items() if k not in BATCH_FIELDS and not k.endswith("_s")}


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """8 small closed meshes, the 40 jobs on them, and each job's output and JSON when run in this
    one process one after another (the CLI's path: advgfx.run_job)."""
    import advgfx

    root = tmp_path_factory.mktemp("library")
    (root / "assets").mkdir()
    (root / "ref").mkdir()
    inputs = []
    for i in range(8):
        V, o, c = meshes.torus(8 + i, 6 + i % 3, R=2.0 + 0.1 * i, triangles=i % 2 == 1)
        inputs.append(root / "assets" / f"torus{i}.obj")
        write_obj(inputs[-1], V, o, c)
    jobs, refs = [], {}
    for op, args, ext in OPS:
        for i, src in enumerate(inputs):
            job_id = f"{op}-{i}"
            job_args = ["--scheme", "catmull-clark", "--levels", "4"] if job_id == SLOW else args
            jobs.append({"id": job_id, "op": op, "args": job_args, "input": f"assets/{src.name}",
                         "output": f"out/{src.stem}_{op}{ext}"})
            ref = root / "ref" / f"{src.stem}_{op}{ext}"
            reports, status, reason = advgfx.run_job(op, job_args, str(src), str(ref))
            assert status == "ok", reason
            refs[job_id] = (ref, reports)
    return root, jobs, refs


def test_two_workers_same_outputs_a_worker_killed_mid_job_and_a_missing_input(library):
    root, jobs, refs = library
    missing = {"id": "missing", "op": "invariants", "input": "assets/nothing.obj", "output": "out/nothing.ply"}
    jobs_file = manifest(root / "jobs.jsonl", jobs + [missing])
    out = root / "out"
    out.mkdir()
    seen, partial, stop = set(), [], threading.Event()

    def watch():  # every output file, the moment it appears, is already complete
        while not stop.is_set():
            for path in out.iterdir():
                if not path.name.startswith(".") and path.name not in seen:
                    seen.add(path.name)
                    ref = refs[next(j["id"] for j in jobs if j["output"] == f"out/{path.name}")][0]
                    if path.stat().st_size != ref.stat().st_size:
                        partial.append(path.name)
            time.sleep(0.01)

    watcher = threading.Thread(target=watch)
    watcher.start()
    start = time.monotonic()
    try:
        code, _, err = batch(jobs_file, "--workers", 2, "-o", root / "results.jsonl",
                             faults={SLOW: {"signal": signal.SIGKILL, "attempts": [1]}})
    finally:
        stop.set()
        watcher.join()
    assert code == 2, err
    assert time.monotonic() - start < 90
    lines = read_results(root / "results.jsonl")
    assert sorted(line["job"] for line in lines) == sorted(j["id"] for j in jobs + [missing])
    by_job = {line["job"]: line for line in lines}
    bad = by_job.pop("missing")
    assert bad["status"] == "bad-input" and "no such file" in bad["reason"]
    assert all(line["status"] == "ok" for line in by_job.values()), err
    assert by_job[SLOW]["attempt"] == 2 and "killed by signal 9 (SIGKILL)" in err
    assert {line["attempt"] for job, line in by_job.items() if job != SLOW} == {1}
    assert len({line["worker"] for line in lines}) >= 2
    assert not partial and len(seen) == 40
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no temporaries left
    for job in jobs:
        ref, reports = refs[job["id"]]
        line = by_job[job["id"]]
        assert line["input"] == str(root / job["input"])
        assert without_times(line) == without_times({**reports[0], "input": str(root / job["input"])})
        assert same_output(root / job["output"], ref), job
    assert len(Path(root / "results.ledger.jsonl").read_text().splitlines()) == 40


def test_resume_after_an_interrupted_run_does_only_the_missing_jobs(library):
    root, jobs, refs = library
    jobs = [dict(j, output=j["output"].replace("out/", "resume/")) for j in jobs if j["id"] != SLOW][:20]
    jobs_file = manifest(root / "resume.jsonl", jobs)
    (root / "resume").mkdir()
    results, ledger = root / "resume_results.jsonl", root / "resume_results.ledger.jsonl"
    run = batch(jobs_file, "--workers", 2, "-o", results, wait=False)
    try:
        deadline = time.monotonic() + 60
        while not (ledger.exists() and len(ledger.read_text().splitlines()) >= 6):
            assert run.poll() is None and time.monotonic() < deadline, run.communicate()[1]
            time.sleep(0.02)
    finally:
        os.killpg(run.pid, signal.SIGKILL)  # the run, its cluster and its workers, mid-flight
        run.communicate(timeout=30)
    done = [json.loads(line)["job"] for line in ledger.read_text().splitlines() if line.endswith("}")]
    assert 6 <= len(done) < len(jobs)
    # judged by content, not by the files merely existing: a done job whose input's bytes changed
    # and one whose output was deleted run again
    by_id = {job["id"]: job for job in jobs}
    changed = root / by_id[done[0]]["input"]
    changed.write_text(changed.read_text() + "# touched\n")
    deleted = next(j for j in done if by_id[j]["input"] != by_id[done[0]]["input"])
    (root / by_id[deleted]["output"]).unlink()
    rerun = {j for j in done if by_id[j]["input"] == by_id[done[0]]["input"]} | {deleted}

    code, _, err = batch(jobs_file, "--workers", 2, "-o", results, "--resume")
    assert code == 0, err
    lines = {line["job"]: line for line in read_results(results)}
    assert {j for j, line in lines.items() if line["status"] == "skipped"} == set(done) - rerun
    assert {j for j, line in lines.items() if line["status"] == "ok"} == set(by_id) - set(done) | rerun
    for job in jobs:
        assert same_output(root / job["output"], refs[job["id"]][0]), job
    assert not [p.name for p in (root / "resume").iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("fault, options, reason", [
    (signal.SIGSEGV, [], "killed by signal 11 (SIGSEGV)"),
    # RSS grows past the nanny's limit (95 % of it): Dask's own memory guard ends the worker
    ("memory", ["--memory-limit", "800MB"], "of its memory limit"),
], ids=["segfault", "memory-exhausted"])
def test_a_job_that_keeps_crashing_its_worker_is_reported_and_the_others_finish(library, fault,
                                                                                 options, reason):
    root, jobs, refs = library
    folder = f"crash-{fault}"
    jobs = [dict(j, output=j["output"].replace("out/", f"{folder}/")) for j in jobs[:4]]
    (root / folder).mkdir()
    doomed = SLOW
    assert doomed in {j["id"] for j in jobs}
    code, lines, err = batch(manifest(root / f"{folder}.jsonl", jobs), "--workers", 2, "--retries", 1,
                             *options, faults={doomed: {"signal": fault}})
    assert code == 1, err
    by_job = {line["job"]: line for line in lines}
    assert len(lines) == len(jobs)
    assert by_job[doomed]["status"] == "crashed" and by_job[doomed]["attempt"] == 2, by_job[doomed]
    assert reason in by_job[doomed]["reason"]
    assert not [p.name for p in (root / folder).iterdir() if p.name.startswith(".")]  # temporaries
    assert not (root / next(j["output"] for j in jobs if j["id"] == doomed)).exists()
    for job in jobs:
        if job["id"] != doomed:
            assert by_job[job["id"]]["status"] == "ok"
            assert same_output(root / job["output"], refs[job["id"]][0])


def test_glob_manifest_on_a_running_scheduler(library, tmp_path):
    """A cluster started as on a SLURM allocation: ``dask scheduler`` and ``dask worker``
    processes of their own (not children of this bpy process), found through a scheduler file."""
    root, jobs, refs = library
    info = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m"]
    started = [subprocess.Popen(dask + ["distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                        "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        started.append(subprocess.Popen(
            dask + ["distributed.cli.dask_worker", "--scheduler-file", str(info), "--nthreads", "1",
                    "--no-dashboard", "--host", "127.0.0.1"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 30
        while not info.exists():
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.05)
        address = json.loads(info.read_text())["address"]
        code, lines, err = batch("--glob", "assets/torus[0-3].obj", "--op", "invariants",
                                 "--out", f"{tmp_path}/{{stem}}.ply", "--scheduler", address, cwd=root)
    finally:
        for proc in reversed(started):
            proc.terminate()
            proc.wait(timeout=30)
    assert code == 0, err
    assert [line["status"] for line in lines] == ["ok"] * 4
    for i in range(4):
        assert same_output(tmp_path / f"torus{i}.ply", refs[f"invariants-{i}"][0])


@pytest.mark.parametrize("content, message", [
    ("not json\n", "not JSON"),
    ('{"op": "invariants", "input": "a.obj", "output": "x.ply"}\n'
     '{"op": "curvature", "input": "b.obj", "output": "x.ply"}\n', "both write"),
    ('{"input": "a.obj"}\n', "'op'"),
])
def test_bad_manifest_exit_2_before_any_cluster(tmp_path, content, message):
    (tmp_path / "jobs.jsonl").write_text(content)
    code, lines, err = batch(tmp_path / "jobs.jsonl")
    assert code == 2 and message in err and lines == []
