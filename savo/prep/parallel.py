"""How prep's tasks run: worker processes forked from savo, loky processes through joblib, or a dask cluster.

Backends (``PrepConfig.backend``, ``savo prep --backend``):

- ``fork``: a ``multiprocessing`` pool whose workers are forked from this
  process. They inherit its imports (numpy, savo), so a worker is ready
  in milliseconds instead of starting an interpreter; the pool is forked at
  the start of :func:`savo.prep.pipeline.prep`, before it scans the tree, and
  each worker imports OpenCV and h5py while the scan runs.
- ``loky``: joblib's loky processes, fresh interpreters (every platform);
  started in a background thread while the tree is scanned
  (:class:`PoolWarmer`).
- ``dask``: the tasks go to a dask.distributed cluster through joblib.
- ``auto`` (the default): ``fork`` on Linux when this process runs no other
  Python thread (forking a threaded process can deadlock the child),
  ``loky`` elsewhere. OpenCV's own worker threads, which Python does not
  see, are stopped while the pool forks (:func:`_fork_pool`).

With one worker every backend but dask runs the tasks in this process. The
shards do not depend on the backend (tests/prep/test_prep_backends.py).
"""

from __future__ import annotations

import os
import sys
import threading
from typing import Any, Dict, Iterator, List, Optional

from savo.errors import SavoError
from savo.prep.worker import Task, WorkerOptions, run_task, warm_up


def available_cores() -> int:
    """CPU cores this process may run on (the affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def resolve_backend(name: str) -> str:
    """The backend ``name`` stands for: ``auto`` becomes ``fork`` or ``loky`` (see the module docstring)."""
    if name != "auto":
        return name
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        return "fork"
    return "loky"


def _fork_worker_init() -> None:
    """Start-up of a forked worker: die with the parent, leave Ctrl-C to it, import what the tasks need."""
    import signal

    parent = os.getppid()
    try:  # Linux: SIGTERM when the parent dies, so a killed prep leaves no worker behind
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and terminates the pool
    warm_up()


def _fork_pool(workers: int):
    """A pool of ``workers`` processes forked from this one, with OpenCV's thread pool stopped meanwhile.

    A child forked while OpenCV's worker threads exist inherits their pool without the threads and hangs in
    its first call that touches the pool (``cv2.setNumThreads``, which a separate worker calls first, or a
    parallel function); ``cv2.setNumThreads(1)`` stops the pool first (it restarts, with the old thread
    count, at the next parallel call here).
    """
    import multiprocessing

    cv2 = sys.modules.get("cv2")
    threads = cv2.getNumThreads() if cv2 is not None else None
    if cv2 is not None:
        cv2.setNumThreads(1)
    try:
        return multiprocessing.get_context("fork").Pool(workers, initializer=_fork_worker_init)
    finally:
        if cv2 is not None:
            cv2.setNumThreads(threads)


def _run_task_args(args) -> Dict[str, Any]:
    return run_task(*args)


class PoolWarmer:
    """Start the loky worker processes (and their imports) in a background thread while prep scans the tree.

    joblib reuses one loky executor per process, so the ``Parallel`` call that runs the tasks finds the
    workers started; :meth:`wait` joins the thread first. Nothing is started for one worker (joblib runs
    in-process then) or for another backend.
    """

    def __init__(self, config) -> None:
        self.workers = config.workers or available_cores()
        self.pids: List[int] = []   # the started workers' process ids
        self.thread = None
        if config.backend == "loky" and self.workers > 1:
            self.thread = threading.Thread(target=self._start, name="savo-prep-warm-up", daemon=True)
            self.thread.start()

    def _start(self) -> None:
        import joblib

        try:
            self.pids = joblib.Parallel(n_jobs=self.workers, backend="loky")(
                joblib.delayed(warm_up)() for _ in range(self.workers))
        except Exception:  # a failed warm-up only costs the time it saves; the real run reports errors
            pass

    def wait(self) -> None:
        if self.thread is not None:
            self.thread.join()
            self.thread = None


class TaskRunner:
    """The workers of one prep run, started when it is made (before the scan) and closed by :meth:`close`.

    ``config.backend`` must be resolved (:func:`resolve_backend`). :meth:`run` yields each task's result as
    it finishes; an error in a task stops the others and is raised here.
    """

    def __init__(self, config) -> None:
        self.config = config
        self.backend = config.backend
        self.workers = config.workers or available_cores()
        self.pool = None
        self.warmer: Optional[PoolWarmer] = None
        if self.backend == "fork" and self.workers > 1:
            self.pool = _fork_pool(self.workers)
        elif self.backend == "loky":
            self.warmer = PoolWarmer(config)

    @property
    def separate_processes(self) -> bool:
        """Whether tasks run outside this process (then each worker runs OpenCV single-threaded)."""
        return self.workers > 1 or self.backend == "dask"

    def ready(self) -> None:
        """Wait for a loky warm-up to finish (the fork pool is ready when made)."""
        if self.warmer is not None:
            self.warmer.wait()

    def run(self, tasks: List[Task], opts: WorkerOptions, distributed=None) -> Iterator[Dict[str, Any]]:
        """Yield task results as they finish."""
        if self.backend == "dask":
            yield from self._dask(tasks, opts, distributed)
        elif not self.separate_processes:  # one worker: in this process, in order
            for task in tasks:
                yield run_task(task, opts)
        elif self.pool is not None:
            try:
                yield from self.pool.imap_unordered(_run_task_args, [(t, opts) for t in tasks], chunksize=1)
            except BaseException:
                self.pool.terminate()  # stop the other tasks now; their half-written shards are removed by prep
                raise
        else:
            import joblib

            n_jobs = min(self.workers, max(len(tasks), 1))
            calls = (joblib.delayed(run_task)(t, opts) for t in tasks)
            yield from joblib.Parallel(n_jobs=n_jobs, backend="loky", return_as="generator_unordered")(calls)

    def _dask(self, tasks, opts, distributed):
        import joblib

        try:
            client = distributed.Client(self.config.scheduler, timeout=20)
        except (OSError, TimeoutError) as exc:
            raise SavoError(f"cannot reach the dask scheduler at {self.config.scheduler} ({exc}); "
                            "check --scheduler.") from None
        try:
            calls = (joblib.delayed(run_task)(t, opts) for t in tasks)
            with joblib.parallel_config(backend="dask"):
                yield from joblib.Parallel(n_jobs=-1, return_as="generator_unordered")(calls)
        finally:
            client.close()

    def close(self) -> None:
        """Let the workers go (a fork pool is joined; loky keeps its reusable workers, as joblib does)."""
        self.ready()
        if self.pool is not None:
            self.pool.close()
            self.pool.join()
            self.pool = None
