"""Dask worker preload for tests/test_batch.py: kills its own worker process in the middle of
chosen jobs, as a segfault or the kernel's OOM killer would.

Loaded through Dask's own configuration (``DASK_DISTRIBUTED__WORKER__PRELOAD``), so the batch
runner has no test hook. ``ADVGFX_TEST_FAULTS`` is a JSON object ``{job id: {"signal": 9,
"after": 0.5, "attempts": [1]}}``: that job's listed attempts (all when ``attempts`` is absent)
get ``signal`` ``after`` seconds into the job. The batch runner's task keys are
``("advgfx-job", job id, attempt, token)``.
"""

import json
import os
import resource
import threading

from distributed import WorkerPlugin



class Faults(WorkerPlugin):
    def __init__(self, faults):
        self.faults = faults
        self.timers = {}

    def transition(self, key, start, finish, **kwargs):
        if start == "executing" and key in self.timers:  # the job ended first: no kill
            self.timers.pop(key).cancel()
        if finish != "executing" or not (isinstance(key, tuple) and key[0] == "advgfx-job"):
            return
        _, job, attempt, _ = key
        fault = self.faults.get(job)
        if fault and attempt in fault.get("attempts", [attempt]):
            timer = threading.Timer(fault["after"], os.kill, (os.getpid(), fault["signal"]))
            timer.daemon = True
            self.timers[key] = timer
            timer.start()


async def dask_setup(worker):
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # a SIGSEGV leaves no core file
    faults = json.loads(os.environ.get("ADVGFX_TEST_FAULTS", "{}"))
    await worker.plugin_add(plugin=Faults(faults), name="advgfx-test-faults")
