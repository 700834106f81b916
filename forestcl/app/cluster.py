"""The Dask executor: a job's tasks on a Dask cluster (the `distributed` extra), and the choice
of where a front end's job runs (`executor`: on a cluster, or in this process).

What travels is a task from `jobs.Job.tasks`: a small dict of the recipe's settings, the
items (frame, shot, window), how to trace, forestcl's version and a hash of its kernel sources,
never arrays or OpenCL objects. A worker whose version or kernels differ refuses the task.
Each worker process keeps one FrameRenderer, so one OpenCL context and program, and with it the
last recipe's grown forest and acceleration structure, for every task it runs.

Dask retries the tasks of a worker that dies (up to `distributed.scheduler.allowed-failures`
times, 3 by default), not a task that raises; every task on the dying worker counts that
death, so a scheduler of one's own should run with `worker-saturation: 1.0` (as the local
cluster does) for the frame that kills its workers to be the one named. A task's key starts
`forestcl-frame-NNNN-` with its first frame, so the workers' logs (and a WorkerPlugin) can
tell which frames it holds.

Imports flags and jobs; nothing else in app/ (Dask only inside the functions that need it, so
that importing this module costs nothing without the extra).
"""

from __future__ import annotations

import contextlib
import json
import logging
import uuid
from concurrent.futures import CancelledError
from typing import Callable, Iterator

from .. import __version__
from ..trace.device import kernel_digest
from .flags import cores
from .jobs import FrameRenderer, InProcess, cap_pocl_threads, render_task, task_label

DISTRIBUTED_HINT = "pip install 'forestcl[distributed]'"


class ClusterError(RuntimeError):
    """The cluster could not finish the run: one line for the command line."""


class VersionMismatch(ClusterError):
    """A worker with another forestcl or other kernels than the client's."""


def threads_per_worker(workers: int) -> int:
    """The PoCL threads of each of a local cluster's workers: the cores shared out."""
    return max(1, cores() // workers)


# ---- on a worker ------------------------------------------------------------------------

# This worker process's FrameRenderer, by how it traces: made by its first task, kept for the
# rest (an OpenCL context cannot be pickled, nor made again cheaply for every task).
_renderers: dict[str, FrameRenderer] = {}


def run_task(task: dict) -> list[dict]:
    """Render a task on this worker (see jobs.render_task), after checking that it comes
    from the same forestcl with the same kernels."""
    mine = (__version__, kernel_digest())
    if (task["forestcl"], task["kernels"]) != mine:
        from distributed import get_worker
        raise VersionMismatch(
            f"worker {get_worker().address} runs forestcl {mine[0]} with kernels {mine[1]}, but "
            f"the client sent {task_label(task)} from forestcl {task['forestcl']} with kernels "
            f"{task['kernels']}: install the same forestcl on the client and every worker")
    how = json.dumps(task["render"], sort_keys=True)
    if how not in _renderers:
        _renderers.clear()
        _renderers[how] = FrameRenderer(**task["render"])
    return render_task(task, _renderers[how])


# ---- on the client ----------------------------------------------------------------------

class Cluster:
    """Runs tasks on a dask.distributed Client; results come back as they finish."""

    def __init__(self, client):
        self.client = client

    def results(self, tasks: list[dict]) -> Iterator[list[dict]]:
        from distributed import as_completed
        from distributed.scheduler import KilledWorker
        token = uuid.uuid4().hex[:8]
        futures = {self.client.submit(run_task, task, pure=False,
                                      key=f"forestcl-frame-{task['items'][0]['frame']:04d}-{token}-{i}"): task
                   for i, task in enumerate(tasks)}
        try:
            for future in as_completed(futures, loop=self.client.loop):
                # Forgotten as soon as it is fetched, so that the workers do not keep every
                # frame's pixels in memory until the run ends.
                task = futures.pop(future)
                try:
                    result = future.result()
                except KilledWorker as e:
                    raise ClusterError(f"{task_label(task)} killed all {e.allowed_failures + 1} "
                                       f"workers that rendered it (the last {e.last_worker.address}): "
                                       f"see the workers' logs") from None
                except CancelledError:
                    raise ClusterError(f"the scheduler was lost (or cancelled the run) before "
                                       f"{task_label(task)} came back; the frames written are "
                                       f"kept for --resume") from None
                future.release()
                yield result
        finally:
            self.client.cancel(list(futures))


@contextlib.contextmanager
def connect(workers: int | None = None, scheduler: str | None = None) -> Iterator[Cluster]:
    """A Cluster on the running scheduler at `scheduler`, or on a local cluster of `workers`
    spawned processes of one Dask thread each (one task at a time on one OpenCL context),
    their PoCL threads capped so that workers x threads <= cores."""
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise ValueError(f"--workers and --scheduler need Dask: {DISTRIBUTED_HINT}") from None
    with contextlib.ExitStack() as stack:
        if scheduler is not None:
            try:
                client = Client(scheduler, set_as_default=False)
            except (OSError, TimeoutError) as e:
                reason = str(e).splitlines()[0] if str(e) else type(e).__name__
                raise ValueError(f"--scheduler: cannot reach {scheduler} (is `dask scheduler` "
                                 f"running there?): {reason}") from None
        else:
            threads = str(threads_per_worker(workers))
            # Forking after OpenCL is initialised hangs: workers are spawned (Dask's default,
            # made sure of here). They import forestcl as they start, not in their first task.
            # Dask's MALLOC_TRIM_THRESHOLD_ for workers turns off glibc's moving mmap threshold,
            # so numpy's large temporaries (the BVH build) fault in fresh pages every time, which
            # slows the first frames down. Its other settings (one OpenMP/BLAS thread) stay.
            environ = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()
                       if k != "MALLOC_TRIM_THRESHOLD_"}
            # One task on a worker at a time (none queued behind it) so that a worker's death
            # counts against the frame it was rendering only, not against a bystander.
            with dask.config.set({"distributed.worker.multiprocessing-method": "spawn",
                                  "distributed.nanny.pre-spawn-environ": environ,
                                  "distributed.scheduler.worker-saturation": 1.0}):
                local = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                     dashboard_address=":0", silence_logs=logging.ERROR,
                                     preload=[__name__], env={"POCL_MAX_PTHREAD_COUNT": threads,
                                                              "POCL_CPU_MAX_CU_COUNT": threads})
            stack.callback(local.close)
            client = Client(local, set_as_default=False)
        stack.callback(client.close)
        yield Cluster(client)


# ---- where a job runs -------------------------------------------------------------------

def executor(workers: int | None = None, scheduler: str | None = None,
             compute_units: int | None = None, local: Callable[[], object] | None = None):
    """Where the flags say a job runs, as a context manager: a Cluster (--workers or
    --scheduler), else `local()` (default: an InProcess) in this process, its PoCL threads
    capped to `compute_units` first."""
    if workers and compute_units and compute_units > threads_per_worker(workers):
        threads = threads_per_worker(workers)
        raise ValueError(f"--compute-units {compute_units}: each of --workers {workers} has "
                         f"{threads} PoCL thread(s) (the cores shared out): at most {threads}")
    if workers or scheduler:
        return connect(workers=workers, scheduler=scheduler)
    cap_pocl_threads(compute_units)
    return contextlib.nullcontext((local or InProcess)())
