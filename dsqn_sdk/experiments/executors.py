"""Where jobs run: ``local`` (this process, or worker processes on this machine) or ``ray``.

An executor takes a list of :class:`~.jobs.Job` and yields a :class:`~.jobs.JobRecord` for each as it
finishes, in any order; the engine journals and orders them. Every job is a pure function of its
params, so the records do not depend on the executor or the number of workers. Jobs whose task has a
batched form (:func:`~.jobs.group_jobs`) go to the workers in groups, as many groups as workers, each
run in one call; the records of a group arrive together when it finishes.

Worker processes of the local executor are fresh Pythons (the ``spawn`` start method) started in
safe-path mode (``PYTHONSAFEPATH=1``, as ``python -P``) and with the working directory and ``''``
taken off the path they inherit, so a module lying in the folder a run is started from is never
imported in place of an installed one.
"""

from __future__ import annotations

import multiprocessing
import os
import socket
import sys
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from ..format.isolation import safe_worker_path
from .jobs import Job, JobRecord, execute_group, group_jobs

RAY_CONNECT_TIMEOUT_S = 5.0
"""how long the ray executor waits for a TCP answer from ``--ray-address`` before giving up"""
RAY_INSTALL_HINT = "Ray is not installed: pip install 'dsqn-sdk[ray]'"


class ExecutorError(RuntimeError):
    """The executor cannot run (Ray missing or not answering, a worker process died)."""


class ExecutorOptionError(ExecutorError, ValueError):
    """An executor that does not exist, or an option it does not take (a usage error)."""


MAX_WORKERS = 4096
"""the most jobs an executor runs at once"""


class Executor:
    name = "executor"

    def run(self, jobs: Sequence[Job]) -> Iterator[JobRecord]:
        raise NotImplementedError

    def close(self) -> None:
        """Release workers or a cluster connection this executor opened."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _worker_init() -> None:
    """Each worker is one CPU's worth of work: BLAS, OpenMP (torch reads it when imported) and numba on one thread."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    torch = sys.modules.get("torch")  # already imported (a Ray worker reused): set it directly
    if torch is not None:
        torch.set_num_threads(1)


class LocalExecutor(Executor):
    """``workers`` = 1 runs the jobs one after another in this process; more use that many worker processes,
    started on the first run and kept until :meth:`close` (so a multi-stage tune pays their start once)."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if not 1 <= workers <= MAX_WORKERS:
            raise ExecutorOptionError(f"workers must be in [1, {MAX_WORKERS}], got {workers}")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def run(self, jobs: Sequence[Job]) -> Iterator[JobRecord]:
        groups = group_jobs(jobs, self.workers)
        if self.workers == 1 or len(groups) <= 1:
            for group in groups:
                yield from execute_group(group)
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_worker_init)
        with safe_worker_path():  # every worker is started by one of these submits
            pending = {self._pool.submit(execute_group, group) for group in groups}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    try:
                        records = future.result()
                    except Exception as exc:  # BrokenProcessPool: a worker died (killed, out of memory)
                        raise ExecutorError(f"a local worker process died: {type(exc).__name__}: {exc}") from None
                    yield from records
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
"""the HTTP/2 client preface and an empty SETTINGS frame: Ray's GCS and client servers speak gRPC over HTTP/2"""


def check_ray_address(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Raise :class:`ExecutorError` unless ``host:port`` (or ``ray://host:port``) answers like a gRPC server.

    A TCP accept alone is not enough (a proxy or a stuck process accepts too): the server must send an
    HTTP/2 SETTINGS frame within ``timeout_s``. ``auto`` and ``local`` are left to Ray.
    """
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ExecutorError(f"Ray address {address!r} is not host:port or ray://host:port")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s) as conn:
            conn.settimeout(timeout_s)
            conn.sendall(HTTP2_PREFACE)
            header = conn.recv(9)
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise ExecutorError(f"Ray address {address} does not answer within {timeout_s:g} s ({reason}); "
                            "start the cluster (ray start --head) or check the address") from None
    if len(header) < 4 or header[3] != 0x04:
        raise ExecutorError(f"Ray address {address} does not answer as a Ray (gRPC) server; check the address "
                            "and port (the head node's GCS port, 6379 by default, or ray://host:10001)")


class RayExecutor(Executor):
    """Jobs as Ray tasks: on a local Ray started here (``num_cpus=workers``) or on the cluster at ``address``."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None,
                 runtime_env: dict | None = None) -> None:
        """``runtime_env`` is passed to ``ray.init`` (e.g. ``{"env_vars": {...}}`` or code to ship to a cluster)."""
        try:
            import ray
        except ImportError:
            raise ExecutorError(RAY_INSTALL_HINT) from None
        self._ray = ray
        self.address = address
        self._started_here = False
        if not ray.is_initialized():
            self._init(address, workers, runtime_env)
        # groups per batched task: one per worker (default: the cluster's CPUs)
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))

    def _init(self, address: str | None, workers: int | None, runtime_env: dict | None) -> None:
        if address is not None:
            check_ray_address(address)
            self._ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
        else:
            self._ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, runtime_env=runtime_env)
            self._started_here = True

    def run(self, jobs: Sequence[Job]) -> Iterator[JobRecord]:
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_execute)
        pending = [remote.remote(group) for group in group_jobs(jobs, self.workers)]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    records = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    raise ExecutorError(f"a Ray worker failed: {type(exc).__name__}: {exc}") from None
                yield from records

    def close(self) -> None:
        if self._started_here:
            self._ray.shutdown()
            self._started_here = False


def _ray_execute(group: list[Job]) -> list[JobRecord]:
    _worker_init()
    return execute_group(group)


EXECUTORS = ("local", "ray")


def check_executor_options(name: str = "local", *, workers: int = 1, ray_address: str | None = None) -> None:
    """An ExecutorOptionError for an executor :func:`make_executor` cannot make with these options (nothing
    is started)."""
    if name not in EXECUTORS:
        raise ExecutorOptionError(f"unknown executor {name!r}; known: {', '.join(EXECUTORS)}")
    if not 1 <= workers <= MAX_WORKERS:
        raise ExecutorOptionError(f"workers must be in [1, {MAX_WORKERS}], got {workers}")
    if name != "ray" and ray_address is not None:
        raise ExecutorOptionError("--ray-address needs --executor ray")


def make_executor(name: str = "local", *, workers: int = 1, ray_address: str | None = None) -> Executor:
    """An executor by name; ``ray_address`` only with ``ray``."""
    check_executor_options(name, workers=workers, ray_address=ray_address)
    if name == "local":
        return LocalExecutor(workers=workers)
    return RayExecutor(workers=workers, address=ray_address)
