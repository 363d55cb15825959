"""Dask worker preload for tests/test_batch.py: kills its own worker process in the middle of
chosen jobs, as a segfault or the kernel's OOM killer would, or makes them use ever more memory
until the worker's nanny ends it for exceeding its memory limit.

Loaded through Dask's own configuration (``DASK_DISTRIBUTED__WORKER__PRELOAD``), so the batch
runner has no test hook. ``ADVGFX_TEST_FAULTS`` is a JSON object ``{job id: {"signal": 9,
"attempts": [1]}}``: that job's listed attempts (all when ``attempts`` is absent) get ``signal``
(or, for ``"signal": "memory"``, allocate 128 MB every 10 ms until the worker is ended) at the
moment the job moves its finished temporary output into place: the job has done all its work
and written a complete hidden temporary file, and the fault comes before the rename. That is the
worst moment for the outputs' atomicity, and it does not depend on how fast the machine runs the
job (a timer "0.25 s into the job" missed a job that took 0.2 s on a faster machine). The batch
runner's task keys are ``("advgfx-job", job id, attempt, token)``.
"""

import json
import os
import resource
import time

from distributed import WorkerPlugin

_armed = {}  # the executing job's fault, by task key (one thread per worker: at most one job)


def _exhaust_memory(step=128 << 20, pause=0.01):
    hoard = []
    while True:  # filled bytes: every page is touched, so it counts in the RSS
        hoard.append(b"\x01" * step)
        time.sleep(pause)


def _replace(real):
    def replace(src, dst, *args, **kwargs):
        name = os.path.basename(os.fspath(src))
        if _armed and name.startswith(".") and ".tmp" in name:
            fault = next(iter(_armed.values()))
            if fault["signal"] == "memory":
                _exhaust_memory()
            os.kill(os.getpid(), fault["signal"])
            while True:  # the signal may be handled on another thread (Blender's crash handler
                time.sleep(1)  # catches SIGSEGV): this job's thread must not go on to the rename
        return real(src, dst, *args, **kwargs)

    return replace


class Faults(WorkerPlugin):
    def __init__(self, faults):
        self.faults = faults

    def transition(self, key, start, finish, **kwargs):
        if start == "executing":  # the job ended first (it wrote no output): no fault
            _armed.pop(key, None)
        if finish != "executing" or not (isinstance(key, tuple) and key[0] == "advgfx-job"):
            return
        _, job, attempt, _ = key
        fault = self.faults.get(job)
        if fault and attempt in fault.get("attempts", [attempt]):
            _armed[key] = fault


async def dask_setup(worker):
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # a SIGSEGV leaves no core file
    os.replace = _replace(os.replace)
    faults = json.loads(os.environ.get("ADVGFX_TEST_FAULTS", "{}"))
    await worker.plugin_add(plugin=Faults(faults), name="advgfx-test-faults")
