"""Dask worker preload for tests/test_batch.py: kills its own worker process in the middle of
chosen jobs, as a segfault or the kernel's OOM killer would, or makes them use ever more memory
until the worker's nanny ends it for exceeding its memory limit.

Loaded through Dask's own configuration (``DASK_DISTRIBUTED__WORKER__PRELOAD``), so the batch
runner has no test hook. ``ADVGFX_TEST_FAULTS`` is a JSON object ``{job id: {"signal": 9,
"after": 0.5, "attempts": [1]}}``: that job's listed attempts (all when ``attempts`` is absent)
get ``signal`` ``after`` seconds into the job (or, for ``"signal": "memory"``, start allocating
128 MB every 10 ms then, until the job ends). The batch runner's task keys are
``("advgfx-job", job id, attempt, token)``.
"""

import json
import os
import resource
import threading
import time

from distributed import WorkerPlugin


def _exhaust_memory(stop, step=128 << 20, pause=0.01):
    hoard = []
    while not stop.is_set():  # filled bytes: every page is touched, so it counts in the RSS
        hoard.append(b"\x01" * step)
        time.sleep(pause)


def _fault(fault, stop):
    if fault["signal"] == "memory":
        _exhaust_memory(stop)
    else:
        os.kill(os.getpid(), fault["signal"])


class Faults(WorkerPlugin):
    def __init__(self, faults):
        self.faults = faults
        self.timers = {}

    def transition(self, key, start, finish, **kwargs):
        if start == "executing" and key in self.timers:  # the job ended first: no kill
            timer, stop = self.timers.pop(key)
            timer.cancel()
            stop.set()
        if finish != "executing" or not (isinstance(key, tuple) and key[0] == "advgfx-job"):
            return
        _, job, attempt, _ = key
        fault = self.faults.get(job)
        if fault and attempt in fault.get("attempts", [attempt]):
            stop = threading.Event()
            timer = threading.Timer(fault["after"], _fault, (fault, stop))
            timer.daemon = True
            self.timers[key] = timer, stop
            timer.start()


async def dask_setup(worker):
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # a SIGSEGV leaves no core file
    faults = json.loads(os.environ.get("ADVGFX_TEST_FAULTS", "{}"))
    await worker.plugin_add(plugin=Faults(faults), name="advgfx-test-faults")
