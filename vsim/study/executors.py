"""Where batches run: in this process, in local worker processes, or on a Ray cluster; one interface.

An executor takes batches (:meth:`submit`, while :attr:`free` > 0) and hands back :class:`Finished`
events (:meth:`wait`): the batch's rows, or ``rows`` None with the reason its worker was lost. It never
decides what to do about a loss (the engine retries). :meth:`close` ends every worker, with ``cancel``
even those still running a batch.

* :class:`InProcess`: one worker, this process (nothing to start; a crash ends the study, which
  resumes).
* :class:`LocalPool`: N worker processes of vsim's own (forkserver where the platform has it, else
  spawn: never a fork of a process that may hold a GL context), one batch each at a time, over a pipe.
  A worker that dies is reported and replaced while the others go on; workers ignore SIGINT (the main
  process decides) and end themselves within a second of the main process's death.
* :class:`RayExecutor`: batches as Ray tasks (one CPU each, no retries of Ray's own), on a cluster at
  ``address`` or on a local Ray started with ``num_cpus``.
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import socket
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_for

from vsim.study.spec import StudyError
from vsim.study.worker import Batch, run_batch

WATCH_PERIOD_S = 0.2
#: How long Ray's wait blocks before the loop looks at a deferred Ctrl-C (raising inside it is a SystemError).
RAY_WAIT_S = 0.5


@dataclass
class Finished:
    batch: Batch
    rows: list[dict] | None  # None: the worker was lost
    reason: str = ""


class InProcess:
    """Runs each batch here, when waited for."""

    workers = 1
    interruptible = True  # Ctrl-C may raise inside wait()

    def __init__(self):
        self.queue: list[Batch] = []

    @property
    def free(self) -> int:
        return 0 if self.queue else 1

    @property
    def busy(self) -> int:
        return len(self.queue)

    def submit(self, batch: Batch) -> None:
        self.queue.append(batch)

    def wait(self) -> list[Finished]:
        batch = self.queue.pop(0)
        return [Finished(batch, run_batch(batch))]

    def close(self, cancel: bool = False) -> None:
        self.queue.clear()


def _watch_parent(parent: int) -> None:
    """End this process once its parent is gone (the main process killed: the forkserver quits with it)."""
    while True:
        time.sleep(WATCH_PERIOD_S)
        if os.getppid() != parent:
            os._exit(1)


def _worker_main(conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group; the main process decides
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    while True:
        try:
            batch = conn.recv()
        except (EOFError, OSError):
            return
        if batch is None:
            return
        conn.send(run_batch(batch))


class _Worker:
    def __init__(self, context):
        self.conn, child = context.Pipe(duplex=True)
        self.process = context.Process(target=_worker_main, args=(child,), daemon=True)
        self.process.start()
        child.close()
        self.batch: Batch | None = None

    def stop(self, kill: bool) -> None:
        if kill:
            self.process.kill()
        else:
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=5)
        self.conn.close()


def start_method() -> str:
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


class LocalPool:
    interruptible = True

    def __init__(self, workers: int):
        self.workers = workers
        self.context = multiprocessing.get_context(start_method())
        if self.context.get_start_method() == "forkserver":
            self.context.set_forkserver_preload(["vsim.study.worker"])
        self.pool = [_Worker(self.context) for _ in range(workers)]

    @property
    def free(self) -> int:
        return sum(worker.batch is None for worker in self.pool)

    @property
    def busy(self) -> int:
        return self.workers - self.free

    def submit(self, batch: Batch) -> None:
        index = next(k for k, worker in enumerate(self.pool) if worker.batch is None)
        worker = self.pool[index]
        try:
            worker.conn.send(batch)
        except (BrokenPipeError, OSError):  # it died while idle: a new one takes the batch
            worker.stop(kill=True)
            worker = self.pool[index] = _Worker(self.context)
            worker.conn.send(batch)
        worker.batch = batch

    def wait(self) -> list[Finished]:
        running = [worker for worker in self.pool if worker.batch is not None]
        handles = {worker.conn: worker for worker in running}
        handles.update({worker.process.sentinel: worker for worker in running})
        finished = []
        for handle in wait_for(list(handles)):
            worker = handles[handle]
            if worker.batch is None:
                continue  # both its pipe and its sentinel were ready
            batch, worker.batch = worker.batch, None
            try:
                if handle is worker.conn or worker.conn.poll():
                    finished.append(Finished(batch, worker.conn.recv()))
                    continue
            except (EOFError, OSError):
                pass
            finished.append(Finished(batch, None, self._replace(worker)))
        return finished

    def _replace(self, worker: _Worker) -> str:
        worker.process.join(timeout=5)
        code = worker.process.exitcode
        reason = f"worker {worker.process.pid} died ({_exit_text(code)})"
        worker.stop(kill=True)
        self.pool[self.pool.index(worker)] = _Worker(self.context)
        return reason

    def close(self, cancel: bool = False) -> None:
        for worker in self.pool:
            worker.stop(kill=cancel or worker.batch is not None)


def _exit_text(code) -> str:
    if code is None:
        return "no exit status"
    if code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return f"signal {-code}"
    return f"exit status {code}"


def _ray_batch(batch: Batch) -> list[dict]:
    import ray

    return run_batch(batch, node=ray.get_runtime_context().get_node_id())


def _require_listening(address: str, named: str, timeout_s: float = 5.0) -> None:
    """StudyError unless something takes a TCP connection at a HOST:PORT address (Ray itself retries an address
    nobody answers for minutes); other forms (``auto``, ``ray://...``) are left to Ray. ``named``: where the address
    came from, for the message (``--address`` or ``RAY_ADDRESS``)."""
    host, colon, port = address.rpartition(":")
    if "://" in address or not colon or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as error:
        raise StudyError(
            f"{named} {address}: nothing answers there ({error.strerror or error}); give a running Ray cluster's HEAD:PORT"
        ) from None


class RayExecutor:
    """Batches as Ray tasks. Connects to ``address`` (an existing cluster; else the one the ``RAY_ADDRESS``
    environment variable names, as Ray's own tools do), or starts a new local Ray with ``num_cpus`` (even where
    ``ray start`` left one running on this machine, which Ray would otherwise join), unless this process is
    connected already; shuts down only a Ray it started."""

    interruptible = False  # Ray's wait returns a SystemError where a signal handler raises inside it

    def __init__(self, address: str | None = None, num_cpus: int | None = None, max_in_flight: int | None = None):
        missing = StudyError("--backend ray: ray is not installed; pip install -e '.[ray]' in vsim's checkout (or pip install ray)")
        try:
            import ray
        except ImportError:
            raise missing from None
        if getattr(ray, "init", None) is None:  # a folder named ray on the path (Ray's own /tmp/ray), no Ray
            raise missing
        self.ray = ray
        self.owned = not ray.is_initialized()
        if self.owned:
            import logging

            named = "--address"
            if address is None and os.environ.get("RAY_ADDRESS"):
                address, named = os.environ["RAY_ADDRESS"], "RAY_ADDRESS"
            if address is not None:
                _require_listening(address, named)
            try:
                if address is None:
                    ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False,
                             logging_level=logging.ERROR, log_to_driver=False)
                else:
                    ray.init(address=address, logging_level=logging.ERROR, log_to_driver=False)
            except (ConnectionError, ValueError, RuntimeError, OSError) as error:
                where = f"{named} {address}" if address is not None else "--backend ray"
                raise StudyError(f"{where}: cannot connect to a Ray cluster ({error})") from None
        cluster = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.workers = min(num_cpus, cluster) if num_cpus else cluster  # --workers caps a cluster's CPUs too
        # a batch queued on each worker beside the running one; only --workers at once where it is fewer than the CPUs
        self.limit = max_in_flight or (2 * self.workers if self.workers == cluster else self.workers)
        self.task = ray.remote(num_cpus=1, max_retries=0)(_ray_batch)
        self.pending: dict = {}

    @property
    def free(self) -> int:
        return max(0, self.limit - len(self.pending))

    @property
    def busy(self) -> int:
        return len(self.pending)

    def submit(self, batch: Batch) -> None:
        self.pending[self.task.remote(batch)] = batch

    def wait(self) -> list[Finished]:
        """The batches done within RAY_WAIT_S (maybe none)."""
        ready, _ = self.ray.wait(list(self.pending), num_returns=1, timeout=RAY_WAIT_S)
        finished = []
        for ref in ready:
            batch = self.pending.pop(ref)
            try:
                finished.append(Finished(batch, self.ray.get(ref)))
            except self.ray.exceptions.LocalRayletDiedError:
                raise StudyError(
                    "--backend ray: this machine's Ray stopped (its raylet died); the finished trials are kept: run "
                    "the same command to resume"
                ) from None
            except self.ray.exceptions.RayTaskError as error:  # the task raised outside a trial (an import, unpickling)
                cause = getattr(error, "cause", None) or error
                first = (str(cause).strip().splitlines() or [""])[0]
                finished.append(Finished(batch, None, f"Ray task failed ({type(cause).__name__}: {first})"))
            except self.ray.exceptions.RayError as error:
                finished.append(Finished(batch, None, f"Ray task lost ({type(error).__name__})"))
        return finished

    def close(self, cancel: bool = False) -> None:
        if cancel:
            for ref in self.pending:
                self.ray.cancel(ref, force=True)
        self.pending.clear()
        if self.owned:
            self.ray.shutdown()
