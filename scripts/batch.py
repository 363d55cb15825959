"""``advgfx.py batch``: the CLI's jobs on a Dask cluster, resumable, nothing lost when a worker dies.

::

    python scripts/advgfx.py batch jobs.jsonl --workers 2 -o results.jsonl
    python scripts/advgfx.py batch --glob "assets/*.obj" --op "subdivide --scheme loop --levels 2" \\
        --out "out/{stem}_loop.obj" --scheduler tcp://head-node:8786 -o results.jsonl --resume

A job is one CLI call on one input: ``{"op": "bake-ao", "args": ["--samples", "64"], "input":
"a.blend", "output": "a_ao.blend"}`` (``output`` optional; ``id`` optional, else the line
number). Relative paths in a manifest are relative to the manifest's folder.

Each Dask worker process (one thread: bpy is one interpreter per process) imports bpy once and
runs many jobs through :func:`advgfx.run_job`, each in a fresh factory scene with cold engine
caches, so a job's output is the one a single CLI call gives. Outputs are written atomically by
the CLI's writers. A worker that dies mid-job has the job resubmitted, up to ``--retries`` times;
after that the job is reported ``crashed`` with the reason (the signal, or the memory limit) and
the others go on. Every job that succeeded is recorded in a ledger (JSONL, fsynced per line,
beside the results): input content hash, op, args, output, output hash. ``--resume`` skips a job
whose record matches and whose output still has the recorded hash.

One result line per job on stdout (or ``-o``): the CLI's JSON of the processed object (several
objects: a list under ``objects``) plus ``job``, ``status`` (ok, skipped, bad-input, error,
crashed), ``attempt``, ``worker``, ``reason`` (when not ok). Exit 0 when every job succeeded or
was already done, 2 when some had bad input (and none failed otherwise), 1 on an internal failure
(a job's internal error, a crash after the retries, or the runner's own).
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import json
import logging
import os
import re
import shlex
import signal
import sys
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEDGER_SUFFIX = ".ledger.jsonl"
STARTED = "advgfx-started"
TASK = "advgfx-job"  # every job's task key is (TASK, job id, attempt, token): one task group


class BatchUsageError(Exception):
    """A bad manifest or bad options: exit status 2 before any job runs."""


# -- jobs -------------------------------------------------------------------------------------
def _job(fields, where, base):
    """A job dict from one manifest entry; paths made absolute (workers may have another cwd)."""
    if not isinstance(fields, dict):
        raise BatchUsageError(f"{where}: a job is a JSON object, not {type(fields).__name__}")
    unknown = set(fields) - {"id", "op", "args", "input", "output"}
    if unknown:
        raise BatchUsageError(f"{where}: unknown job fields {sorted(unknown)}")
    op, args = fields.get("op"), fields.get("args", [])
    if not isinstance(op, str) or not op:
        raise BatchUsageError(f"{where}: 'op' (a subcommand name) is required")
    if not isinstance(args, list) or not all(isinstance(a, (str, int, float)) for a in args):
        raise BatchUsageError(f"{where}: 'args' is a list of words, e.g. [\"--levels\", \"2\"]")
    if not isinstance(fields.get("input"), str):
        raise BatchUsageError(f"{where}: 'input' (a file path) is required")
    output = fields.get("output")
    if output is not None and not isinstance(output, str):
        raise BatchUsageError(f"{where}: 'output' is a file path or absent")
    return {"job": str(fields.get("id", where.rsplit(":", 1)[-1])), "op": op,
            "args": [str(a) for a in args], "input": os.path.join(base, fields["input"]),
            "output": os.path.join(base, output) if output else None}


def read_manifest(path):
    """The jobs of a JSONL manifest (blank lines and lines starting with # are skipped)."""
    path = Path(path)
    if not path.is_file():
        raise BatchUsageError(f"{path}: no such manifest")
    base = str(path.resolve().parent)
    jobs = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            fields = json.loads(line)
        except json.JSONDecodeError as err:
            raise BatchUsageError(f"{path}:{n}: not JSON ({err.msg})") from None
        jobs.append(_job(fields, f"{path}:{n}", base))
    return _checked(jobs)


def glob_manifest(pattern, op_words, out_template=None):
    """One job per file matching ``pattern``, all with the subcommand and arguments ``op_words``
    (one shell-quoted string); ``out_template`` names each output with ``{stem}``, ``{name}``,
    ``{suffix}``, ``{parent}`` of the input (e.g. ``"out/{stem}_loop.obj"``)."""
    words = shlex.split(op_words)
    if not words:
        raise BatchUsageError("--op names the subcommand for every file, e.g. --op 'invariants'")
    files = sorted(glob.glob(pattern, recursive=True))
    if not files:
        raise BatchUsageError(f"--glob {pattern!r} matches no file")
    jobs = []
    for n, name in enumerate(files, 1):
        p = Path(name)
        output = out_template.format(stem=p.stem, name=p.name, suffix=p.suffix,
                                     parent=str(p.parent)) if out_template else None
        jobs.append(_job({"id": str(n), "op": words[0], "args": words[1:], "input": name,
                          "output": output}, f"--glob:{n}", os.getcwd()))
    return _checked(jobs)


def _checked(jobs):
    """Refuse what would make results ambiguous: two jobs with one id or one output file."""
    if not jobs:
        raise BatchUsageError("the manifest holds no jobs")
    seen, outputs = set(), {}
    for job in jobs:
        if job["job"] in seen:
            raise BatchUsageError(f"job id {job['job']!r} appears twice")
        seen.add(job["job"])
        if job["output"]:
            out = os.path.realpath(job["output"])
            if out in outputs:
                raise BatchUsageError(f"jobs {outputs[out]} and {job['job']} both write {job['output']}")
            outputs[out] = job["job"]
    return jobs


# -- the ledger ---------------------------------------------------------------------------------
def file_sha256(path):
    """Hex SHA-256 of a file's content, None when it cannot be read."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


def job_key(input_sha256, job):
    """What makes a job the same job: its input's content, subcommand, arguments and output."""
    words = json.dumps([input_sha256, job["op"], job["args"], job["output"]])
    return hashlib.sha256(words.encode()).hexdigest()


class Ledger:
    """Append-only JSONL record of the jobs that succeeded, one fsynced line each."""

    def __init__(self, path):
        self.path = Path(path)
        self.records = {}
        if self.path.is_file():
            for line in self.path.read_text(encoding="utf-8").splitlines():
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:  # a line cut short by a kill: that job reruns
                    continue
                self.records[record["key"]] = record
        self._fh = None

    def done(self, job):
        """The record of an identical earlier job whose output is still the one it wrote."""
        record = self.records.get(job_key(file_sha256(job["input"]), job))
        if record is None:
            return None
        if job["output"] and file_sha256(job["output"]) != record["output_sha256"]:
            return None
        return record

    def add(self, job, result):
        record = {"key": job_key(result["input_sha256"], job), "job": job["job"], "op": job["op"],
                  "args": job["args"], "input": job["input"], "input_sha256": result["input_sha256"],
                  "output": job["output"], "output_sha256": result["output_sha256"],
                  "worker": result["worker"], "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        if self._fh is None:
            self._fh = open(self.path, "a", encoding="utf-8")
        self._fh.write(json.dumps(record) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.records[record["key"]] = record

    def close(self):
        if self._fh is not None:
            self._fh.close()


# -- the worker side ----------------------------------------------------------------------------
def run_on_worker(job, root, attempt=0):
    """Run one job in this (warm) worker process; shipped to the workers by value.

    Tells the client it started (topic ``advgfx-started``: a worker that dies has its queued
    tasks failed too, and only a job that started counts an attempt). The first job of a
    process moves file descriptor 1 to stderr (Blender's C code prints there) and imports bpy;
    later jobs reuse it. ``$ADVGFX_ROOT`` on a worker overrides the client's
    repository path ``root`` (a cluster whose nodes see the repository elsewhere)."""
    scripts = os.path.join(os.environ.get("ADVGFX_ROOT", root), "scripts")
    if scripts not in sys.path:
        sys.path.insert(0, scripts)
    if "bpy" not in sys.modules:
        sys.stdout.flush()
        os.dup2(2, 1)
    import advgfx

    try:
        from distributed import get_worker

        this = get_worker()
        worker = this.address
        this.log_event(STARTED, [job["job"], attempt])
    except (ImportError, ValueError):
        worker = None
    start, started_at, cpu = time.perf_counter(), time.time(), time.process_time()
    input_sha256 = file_sha256(job["input"])
    reports, status, reason = advgfx.run_job(job["op"], job["args"], job["input"], job["output"])
    output_sha256 = file_sha256(job["output"]) if status == "ok" and job["output"] else None
    return {"reports": reports, "status": status, "reason": reason, "worker": worker,
            "pid": os.getpid(), "input_sha256": input_sha256, "output_sha256": output_sha256,
            "job_time_s": round(time.perf_counter() - start, 6), "started": round(started_at, 3),
            "job_cpu_s": round(time.process_time() - cpu, 6)}


def _warm(root):
    """Import bpy and the toolkit in a worker before its first job (jobs then time alike)."""
    job = {"job": "warm-up", "op": "batch", "args": [], "input": os.devnull, "output": None}
    return run_on_worker(job, root)["pid"]


def by_value(func):
    """``func`` wrapped so that the scheduler and the workers need not import this module.

    Plain pickle refuses a local function, so Dask falls back to cloudpickle for the task, and
    cloudpickle ships this module's functions by value once the module is registered so; the
    workers then need only the repository for :mod:`advgfx` (see :func:`run_on_worker`)."""
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])

    def call(*args):
        return func(*args)

    return call


def warm_up(client):
    """Run :func:`_warm` once on every worker, in its task thread (where the jobs run)."""
    workers = list(client.scheduler_info()["workers"])
    warm = by_value(_warm)
    futures = [client.submit(warm, str(ROOT), workers=[w], allow_other_workers=False, pure=False,
                             key=f"advgfx-warm-{uuid.uuid4().hex[:8]}") for w in workers]
    client.gather(futures, errors="skip")  # a worker lost now only means a cold first job


# -- the cluster --------------------------------------------------------------------------------
class DeathLog(logging.Handler):
    """Why worker processes died, from the nannies' log (local clusters: they run here).

    Keeps ``pid -> reason`` ("killed by signal 11 (SIGSEGV)", "exceeded its memory limit")
    and passes the nannies' warnings on to stderr."""

    _death = re.compile(r"Worker process (\d+) (was killed by signal (\d+)|exited with status (-?\d+))")
    _memory = re.compile(r"\(pid=(\d+)\) exceeded (\d+%) memory budget")

    def __init__(self):
        super().__init__(logging.INFO)
        self.reasons = {}

    def emit(self, record):
        message = record.getMessage()
        if m := self._death.search(message):
            if m.group(3):
                sig = int(m.group(3))
                name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else "?"
                reason = f"killed by signal {sig} ({name})"
            else:
                reason = f"exited with status {m.group(4)}"
            self.reasons.setdefault(int(m.group(1)), reason)
        elif m := self._memory.search(message):
            self.reasons[int(m.group(1))] = f"exceeded {m.group(2)} of its memory limit"
        if record.levelno >= logging.WARNING:
            print(f"advgfx batch: {message}", file=sys.stderr)

    def reason(self, pid, wait=0.5):
        """Why the process ``pid`` died; its nanny may log it a moment after the scheduler
        reported the death, hence a short wait for a local worker's reason."""
        deadline = time.monotonic() + wait
        while pid not in self.reasons and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.reasons.get(pid, "died (see the worker's log)")


def open_cluster(scheduler=None, workers=2, memory_limit="auto"):
    """``(client, cluster, deaths)``: a client of the cluster at ``scheduler``, or of a new local
    cluster of ``workers`` single-threaded processes on 127.0.0.1 (``cluster`` to close)."""
    import dask
    from distributed import Client, LocalCluster

    deaths = DeathLog()
    if scheduler:
        return Client(scheduler, timeout="30s"), None, deaths
    # we resubmit a job whose worker died ourselves (and count the attempts): the scheduler's
    # own reruns would hide them
    dask.config.set({"distributed.scheduler.allowed-failures": 0,
                     # a worker holds only the job it runs: a death fails no queued job
                     "distributed.scheduler.worker-saturation": 1.0})
    nanny_log = logging.getLogger("distributed.nanny")
    nanny_log.setLevel(logging.INFO)
    nanny_log.propagate = False
    nanny_log.addHandler(deaths)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, memory_limit=memory_limit,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster, deaths


def close_cluster(client, cluster, deaths):
    client.close()
    if cluster is not None:
        cluster.close()
    logging.getLogger("distributed.nanny").removeHandler(deaths)


# -- the client side ----------------------------------------------------------------------------
class Progress:
    """A progress bar with rate and ETA on stderr (redrawn in place on a terminal, else a line at
    most every 10 s)."""

    def __init__(self, total, stream=sys.stderr):
        self.total, self.stream, self.tty = total, stream, stream.isatty()
        self.done = self.failed = self.skipped = 0
        self.start = time.monotonic()
        self.last, self.shown = 0.0, -1

    def update(self, status, final=False):
        if status is not None:
            self.done += 1
            self.failed += status not in ("ok", "skipped")
            self.skipped += status == "skipped"
        now = time.monotonic()
        if not (self.tty or now - self.last > 10 or (final and self.shown != self.done)):
            return
        self.last, self.shown = now, self.done
        ran = self.done - self.skipped
        rate = ran / (now - self.start) if ran else 0.0
        eta = (self.total - self.done) / rate if rate else float("nan")
        bar = "#" * (30 * self.done // max(self.total, 1))
        text = (f"[{bar:<30}] {self.done}/{self.total} jobs, {self.failed} failed, "
                f"{rate:.2f} jobs/s, ETA {_clock(eta)}")
        self.stream.write(("\r" + text if self.tty else text + "\n") + ("\n" if final and self.tty else ""))
        self.stream.flush()


def _clock(seconds):
    if seconds != seconds:
        return "--:--"
    s = int(seconds + 0.5)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _result_line(job, status, attempt=0, worker=None, reason=None, reports=(), **extra):
    """The CLI's JSON of the job's object plus the job's own fields (``op`` and ``input`` as the
    CLI gives them; a job without reports has the subcommand and its input path)."""
    line = {"job": job["job"], "status": status, "attempt": attempt, "worker": worker,
            "output": job["output"]}
    if reason:
        line["reason"] = reason
    line.update(extra)
    if len(reports) == 1:
        return {**reports[0], **line}
    line = {"op": job["op"], "input": job["input"], **line}
    if reports:
        line["objects"] = list(reports)
    return line


def _remove_temporaries(output):
    """Temporary files a killed attempt left beside its output (``atomic_path``'s names)."""
    if not output:
        return
    directory, name = os.path.split(output)
    stem, ext = os.path.splitext(name)
    for tmp in glob.glob(os.path.join(glob.escape(directory or "."), f".{glob.escape(stem)}.*.tmp{ext}*")):
        try:
            os.remove(tmp)
        except OSError:
            pass


def run_jobs(client, jobs, emit, retries=2, ledger=None, resume=False, deaths=None, progress=None):
    """Run ``jobs`` on ``client``'s cluster; ``emit(line)`` once per job as it finishes.

    Returns the count of each status."""
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    run = by_value(run_on_worker)
    deaths = deaths or DeathLog()
    counts = {}

    def finish(line):
        emit(line)
        counts[line["status"]] = counts.get(line["status"], 0) + 1
        if progress:
            progress.update(line["status"])

    running, queue, started, unstarted = {}, as_completed(), set(), {}
    client.subscribe_topic(STARTED, lambda event: started.add(tuple(event[1])))

    def submit(job, attempt):
        _remove_temporaries(job["output"])  # left by a run or an attempt that was killed
        key = (TASK, job["job"], attempt, uuid.uuid4().hex[:8])
        future = client.submit(run, job, str(ROOT), attempt, key=key, pure=False)
        running[future.key] = (job, attempt)
        queue.add(future)

    for job in jobs:
        record = ledger.done(job) if (resume and ledger) else None
        if record:
            finish(_result_line(job, "skipped", worker=record["worker"], done=record["finished"]))
        else:
            submit(job, 1)
    for future in queue:
        job, attempt = running.pop(future.key)
        if future.status == "finished":
            r = future.result()
            line = _result_line(job, r["status"], attempt, r["worker"], r["reason"], r["reports"],
                                job_time_s=r["job_time_s"], job_cpu_s=r["job_cpu_s"],
                                started=r["started"])
            if r["status"] == "ok" and ledger is not None:
                ledger.add(job, r)
        else:
            error = future.exception()
            if isinstance(error, KilledWorker) and not _started(started, job, attempt):
                # it was only waiting on the worker that died: not an attempt (a job that kills
                # its worker before the start is announced counts after a few rounds)
                unstarted[job["job"]] = unstarted.get(job["job"], 0) + 1
                if unstarted[job["job"]] <= retries + 2:
                    future.release()
                    submit(job, attempt)
                    continue
            if isinstance(error, KilledWorker):
                reason = f"worker {deaths.reason(error.last_worker.pid)} while running the job"
                if attempt <= retries:
                    print(f"advgfx batch: job {job['job']}: {reason}; attempt {attempt + 1}",
                          file=sys.stderr)
                    future.release()
                    submit(job, attempt + 1)
                    continue
                line = _result_line(job, "crashed", attempt, error.last_worker.address,
                                    f"{reason} (attempt {attempt} of {retries + 1})")
                _remove_temporaries(job["output"])
            else:  # the task itself failed outside run_job (e.g. no bpy on that worker)
                line = _result_line(job, "error", attempt, None, f"{type(error).__name__}: {error}")
        future.release()
        finish(line)
    return counts


def _started(started, job, attempt):
    """Whether the worker announced this attempt before it died (the announcement travels ahead
    of the death on the scheduler's stream; a short wait covers a slow subscription)."""
    for _ in range(10):
        if (job["job"], attempt) in started:
            return True
        time.sleep(0.02)
    return False


def exit_status(counts):
    """0 all ok or skipped, 2 some bad input and nothing worse, 1 any internal failure."""
    if counts.get("error") or counts.get("crashed"):
        return 1
    return 2 if counts.get("bad-input") else 0


def _parser():
    p = argparse.ArgumentParser(prog="advgfx.py batch", description=__doc__.split("\n\n")[0])
    p.add_argument("manifest", nargs="?", metavar="JOBS.jsonl", help="one JSON job per line")
    p.add_argument("--glob", help="make the manifest from the files matching this pattern")
    p.add_argument("--op", help="with --glob: subcommand and arguments for every file, one string")
    p.add_argument("--out", help="with --glob: output name template, e.g. 'out/{stem}_ao.blend'")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786)")
    where.add_argument("--workers", type=int, default=2, help="local cluster size (default 2)")
    p.add_argument("--memory-limit", default="auto",
                   help="local workers: memory per worker before it is restarted (e.g. 4GB)")
    p.add_argument("--retries", type=int, default=2,
                   help="reruns of a job whose worker died (default 2)")
    p.add_argument("--resume", action="store_true", help="skip jobs the ledger records as done")
    p.add_argument("--ledger", help="the ledger (default: RESULTS.ledger.jsonl, else beside JOBS)")
    p.add_argument("-o", "--output", metavar="RESULTS.jsonl", help="result lines (default stdout)")
    return p


def _ledger_path(args):
    if args.ledger:
        return Path(args.ledger)
    if args.output:
        return Path(args.output).with_suffix(LEDGER_SUFFIX)
    if args.manifest:
        return Path(args.manifest).with_suffix(LEDGER_SUFFIX)
    return None


def main(argv, out=sys.stdout):
    """``advgfx.py batch ...``; result lines go to ``out`` unless ``-o``. Returns the exit status."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return 0 if exit_.code == 0 else 2
    try:
        if bool(args.manifest) == bool(args.glob):
            raise BatchUsageError("give a manifest JOBS.jsonl or --glob PATTERN --op '...'")
        if args.glob and not args.op:
            raise BatchUsageError("--glob needs --op 'SUBCOMMAND [ARGS]'")
        if args.workers < 1 or args.retries < 0:
            raise BatchUsageError("--workers must be >= 1 and --retries >= 0")
        jobs = read_manifest(args.manifest) if args.manifest else glob_manifest(args.glob, args.op, args.out)
        ledger_path = _ledger_path(args)
        if args.resume and ledger_path is None:
            raise BatchUsageError("--resume needs a ledger: give -o RESULTS.jsonl or --ledger")
        import distributed  # noqa: F401
    except BatchUsageError as err:
        print(f"advgfx batch: {err}", file=sys.stderr)
        return 2
    except ImportError:
        print("advgfx batch: Dask is not importable (pip install 'dask[distributed]')", file=sys.stderr)
        return 2
    for folder in {os.path.dirname(job["output"]) for job in jobs if job["output"]}:
        os.makedirs(folder, exist_ok=True)  # the manifest names them; the CLI would refuse
    ledger = Ledger(ledger_path) if ledger_path else None
    results = open(args.output, "w", encoding="utf-8") if args.output else out

    def emit(line):
        results.write(json.dumps(line) + "\n")
        results.flush()

    client = cluster = deaths = None
    try:
        client, cluster, deaths = open_cluster(args.scheduler, args.workers, args.memory_limit)
        warm_up(client)
        progress = Progress(len(jobs))
        counts = run_jobs(client, jobs, emit, args.retries, ledger, args.resume, deaths, progress)
        progress.update(None, final=True)
        print("advgfx batch: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())), file=sys.stderr)
        return exit_status(counts)
    except Exception:  # the runner's own failure (cluster unreachable, ...): exit 1 with the trace
        import traceback

        traceback.print_exc()
        return 1
    finally:
        if client is not None:
            close_cluster(client, cluster, deaths)
        if ledger:
            ledger.close()
        if args.output:
            results.close()
