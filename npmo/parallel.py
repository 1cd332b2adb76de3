"""Where episodes run: one engine for every benchmark and for expert data collection.

``run_jobs(fn, jobs, engine)`` runs ``fn(job)`` for every job and yields ``(index, result)`` as
each finishes, in whatever order they finish. The engine is data (:class:`Engine`):

- ``ray`` (the default): Ray tasks on a local Ray instance with ``workers`` CPUs, or on the cluster
  at ``address``. A task whose worker process dies (killed, out of memory, a node lost) is run
  again on another worker by Ray (``TASK_RETRIES``); each job's result is yielded once, whatever
  retries it took, so nothing is counted twice.
- ``processes``: a spawn pool of ``workers`` processes on this host, for machines without Ray; a
  worker that dies stops the run with an EngineError (what finished is in the journal).
- one worker and no address: in this process, no pool at all.

Results never depend on the engine: every job carries its own seeds, and ``fn`` is the same
module-level function whichever engine runs it. At most ``IN_FLIGHT_PER_WORKER`` jobs per worker are in flight at once, so
a journal written as results arrive (:mod:`npmo.journal`) is never far behind the work.
"""

from __future__ import annotations

import abc
import contextlib
import functools
import logging
import os
import socket
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from npmo.worker_exit import exit_with_parent

ENGINES = ("ray", "processes")
TASK_RETRIES = 3  # reruns of a task whose worker died (Ray's system failures; an exception is not retried)
CONNECT_TIMEOUT_S = 3.0  # a cluster address that does not accept a connection within this is refused
# Jobs handed out per worker at a time: one running and one waiting, so that a worker never idles
# while its last result travels back; a journal is at most this many jobs per worker behind.
IN_FLIGHT_PER_WORKER = 2
PROBE_TIMEOUT_S = 10.0  # ... and one that accepts but lets no Ray driver join within this
_initialised_here = False  # whether this process has run its worker set-up (``_setup_worker``)


class EngineError(Exception):
    """The engine cannot run: a cluster that does not answer, Ray missing, a bad address."""


@dataclass(frozen=True)
class Engine:
    """How to run jobs. ``workers``: jobs in flight at once (local Ray: its CPUs too); ``address``:
    a Ray cluster ``host:port`` (None: a local Ray instance started for this run)."""

    kind: str = "ray"
    workers: int = 1
    address: str | None = None
    pool: bool = False  # one worker still in a worker process (a measurement of the engine itself)

    def __post_init__(self) -> None:
        if self.kind not in ENGINES:
            raise EngineError(f"engine {self.kind!r} is not one of {', '.join(ENGINES)}")
        if self.workers < 1:
            raise EngineError(f"workers must be at least 1 (got {self.workers})")
        if self.address is not None and self.kind != "ray":
            raise EngineError("a cluster address needs the ray engine")

    @property
    def in_process(self) -> bool:
        return self.workers == 1 and self.address is None and not self.pool

    def describe(self) -> dict:
        return {"engine": "in-process" if self.in_process else self.kind, "workers": self.workers, "address": self.address}

    def label(self) -> str:
        return "in process" if self.in_process else f"{self.kind}, {self.workers} worker{'s' if self.workers > 1 else ''}"


def default_workers() -> int:
    """As many workers as this process may use cores."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _setup_worker() -> None:
    """Once per worker process: one thread for torch and numba (a worker is one core's share)."""
    global _initialised_here
    if _initialised_here:
        return
    _initialised_here = True
    import torch

    torch.set_num_threads(1)
    exit_with_parent()


def _call(fn: Callable[[Any], Any], index: int, job: Any) -> tuple[int, Any]:
    _setup_worker()
    return index, fn(job)


HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])  # RFC 9113 3.4 + empty SETTINGS
HTTP2_SETTINGS = 4  # frame type a server's connection preface starts with


@functools.lru_cache(maxsize=8)  # an address that answered is not probed again (the CLI checks before any work)
def check_address(address: str) -> tuple[str, int]:
    """``host:port`` of a Ray cluster head that answers, or EngineError within a few seconds
    (``ray.init`` alone waits minutes on an address that never answers, or answers but is no Ray
    head). The head's GCS is a gRPC server: it must accept a connection and answer an HTTP/2
    preface with its SETTINGS frame, each within ``CONNECT_TIMEOUT_S``."""
    host, sep, port_text = address.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise EngineError(f"--ray-address {address[:80]!r}: expected host:port (the head node's GCS port, 6379 by default)")
    port = int(port_text)
    try:
        with socket.create_connection((host.strip("[]"), port), timeout=CONNECT_TIMEOUT_S) as connection:
            connection.sendall(HTTP2_PREFACE)
            reply = connection.recv(9)
    except OSError as exc:
        reason = "no answer" if isinstance(exc, socket.timeout) else (exc.strerror or str(exc))
        raise EngineError(f"--ray-address {address}: no Ray cluster answers there ({reason} within {CONNECT_TIMEOUT_S:.0f} s)") from None
    if len(reply) < 4 or reply[3] != HTTP2_SETTINGS:
        raise EngineError(f"--ray-address {address}: something answers there but not a Ray head (no gRPC reply); "
                          "give the head's GCS port (ray start --head prints it)")
    _probe_with_ray(address)
    return host, port


def _probe_with_ray(address: str) -> None:
    """Join the cluster from a child process that is killed after ``PROBE_TIMEOUT_S``: a gRPC server
    that is not a Ray head (or a proxy answering for any address) keeps ``ray.init`` retrying for
    a minute, and nothing interrupts it in this process."""
    import subprocess
    import sys

    code = ("import logging, sys, ray; ray.init(address=sys.argv[1], logging_level=logging.ERROR, log_to_driver=False, "
            "include_dashboard=False); ray.shutdown()")
    try:
        done = subprocess.run([sys.executable, "-c", code, address], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              timeout=PROBE_TIMEOUT_S, text=True)
    except subprocess.TimeoutExpired as exc:
        said = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        raise EngineError(f"--ray-address {address}: answers, but no Ray head let us join within {PROBE_TIMEOUT_S:.0f} s "
                          f"({_ray_reason(said)})") from None
    if done.returncode != 0:
        raise EngineError(f"--ray-address {address}: ray could not join the cluster ({_ray_reason(done.stderr)})")


def _ray_reason(stderr: str) -> str:
    """What a failed join said, in a few words: Ray logs the GCS's answer once a second."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    if any("InvalidAuthToken" in line for line in lines):
        return ("the cluster uses token authentication: set RAY_AUTH_MODE=token here, with RAY_AUTH_TOKEN or the head's ~/.ray/auth_token; "
                "see docs.ray.io ray-security/token-auth")
    answers = [line.split("GCS server:", 1)[1].strip() for line in lines if "GCS server:" in line]
    if answers:
        return f"its answer: {answers[-1][:160]}"
    return lines[-1][:200] if lines else "is it the head's GCS port, and the same Ray version?"


class _RayRun:
    """A Ray connection for one ``run_jobs``: a local instance it started (shut down at the end) or
    a cluster it joined."""

    def __init__(self, engine: Engine):
        try:
            import ray
        except ImportError:
            raise EngineError("the ray engine needs the ray package (pip install 'ray>=2.40'); "
                              "--engine processes runs on this host without it") from None
        self.ray = ray
        self.started = False
        if ray.is_initialized():
            return
        if engine.address is not None:
            check_address(engine.address)
        # Ray's banners (its token-authentication notice among them) stay out of a benchmark's output;
        # its warnings and errors still print.
        options: dict[str, Any] = dict(include_dashboard=False, log_to_driver=True, logging_level=logging.ERROR,
                                       configure_logging=True)
        try:
            if engine.address is None:
                with _import_path_for_local_workers():
                    ray.init(num_cpus=engine.workers, **options)
            else:
                ray.init(address=engine.address, **options)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise EngineError(f"ray could not start{' at ' + engine.address if engine.address else ''}: "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        self.started = True

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


@contextlib.contextmanager
def _import_path_for_local_workers() -> Iterator[None]:
    """While a local Ray instance starts, PYTHONPATH holds this process's import path: its workers
    (children of the raylet, which inherits this environment) import the job functions by name from
    wherever this process found them, as a spawn pool's workers do. Restored afterwards."""
    before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = before


def _unwrap(exc: BaseException) -> BaseException:
    """The exception a job raised, not Ray's wrapper around it (so the CLI's one-line errors still apply)."""
    cause = getattr(exc, "cause", None)
    return cause if isinstance(cause, BaseException) else exc


@dataclass(frozen=True)
class Shared:
    """A value many jobs of a batch read (a network's weights): on Ray put into the object store once
    and fetched by each worker that runs such a job, elsewhere the value itself. ``get`` in the job."""

    value: Any = None
    ref: Any = None

    def get(self) -> Any:
        if self.ref is None:
            return self.value
        import ray

        return ray.get(self.ref)


class Session(abc.ABC):
    """An engine started once for any number of batches of jobs (training hands out a batch of
    rollouts per iteration to the same workers, which keep what they loaded). Use
    :func:`open_session`; ``run`` yields ``(index, fn(jobs[index]))`` as each job finishes."""

    @abc.abstractmethod
    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            started: Callable[[], object] | None = None) -> Iterator[tuple[int, Any]]:
        """``(index, fn(jobs[index]))`` for every job, as each finishes."""

    def share(self, value: Any) -> Shared:
        """``value`` for every job of the next batches to read (``Shared.get``), sent once."""
        return Shared(value=value)

    def close(self) -> None:
        pass


class _InProcess(Session):
    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            started: Callable[[], object] | None = None) -> Iterator[tuple[int, Any]]:
        if started is not None:
            started()
        for index, job in enumerate(jobs):
            yield index, fn(job)


class _ProcessPool(Session):
    """A spawn pool (EGL and numba do not survive a fork). A worker that dies breaks the pool: that
    is an EngineError here (the ray engine reruns its job elsewhere instead)."""

    def __init__(self, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.workers = workers
        self.pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))

    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            started: Callable[[], object] | None = None) -> Iterator[tuple[int, Any]]:
        from concurrent.futures import FIRST_COMPLETED, Future, wait
        from concurrent.futures.process import BrokenProcessPool

        queue = iter(enumerate(jobs))
        pending: set[Future] = set()

        def submit() -> None:
            item = next(queue, None)
            if item is not None:
                pending.add(self.pool.submit(_call, fn, item[0], item[1]))

        if started is not None:
            started()
        for _ in range(IN_FLIGHT_PER_WORKER * self.workers):
            submit()
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                try:
                    index, result = future.result()
                except BrokenProcessPool:
                    raise EngineError("a worker process died (killed, or out of memory); the processes engine cannot "
                                      "rerun its job: resume with --resume, or use --engine ray") from None
                submit()
                yield index, result

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class _RaySession(Session):
    def __init__(self, engine: Engine):
        self.connection = _RayRun(engine)
        self.workers = engine.workers
        ray = self.connection.ray
        self.remote = ray.remote(num_cpus=1, max_retries=TASK_RETRIES)(_call)

    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            started: Callable[[], object] | None = None) -> Iterator[tuple[int, Any]]:
        ray = self.connection.ray
        fn_ref = ray.put(fn)
        pending: list = []
        queue = iter(enumerate(jobs))

        def submit() -> None:
            item = next(queue, None)
            if item is not None:
                pending.append(self.remote.remote(fn_ref, item[0], item[1]))

        if started is not None:
            started()
        for _ in range(IN_FLIGHT_PER_WORKER * self.workers):
            submit()
        try:
            while pending:
                finished, pending = ray.wait(pending, num_returns=1)
                try:
                    index, result = ray.get(finished[0])
                except ray.exceptions.RayTaskError as exc:
                    raise _unwrap(exc) from None
                except ray.exceptions.WorkerCrashedError as exc:
                    raise EngineError(f"a worker died {TASK_RETRIES + 1} times on one job; giving up "
                                      f"({str(exc).splitlines()[0]})") from None
                submit()
                yield index, result
        finally:
            for ref in pending:  # a batch left early (an error, enough results): its jobs are not run on
                ray.cancel(ref, force=False)

    def share(self, value: Any) -> Shared:
        return Shared(ref=self.connection.ray.put(value))

    def close(self) -> None:
        self.connection.close()


@contextlib.contextmanager
def open_session(engine: Engine) -> Iterator[Session]:
    """The engine, started (a Ray instance, joined cluster or pool), for as many ``run`` as needed."""
    session: Session
    if engine.in_process:
        session = _InProcess()
    elif engine.kind == "processes":
        session = _ProcessPool(engine.workers)
    else:
        session = _RaySession(engine)
    try:
        yield session
    finally:
        session.close()


def run_jobs(fn: Callable[[Any], Any], jobs: Sequence[Any], engine: Engine,
             started: Callable[[], object] | None = None) -> Iterator[tuple[int, Any]]:
    """``(index, fn(jobs[index]))`` for every job, as each finishes. ``fn`` must be a module-level
    function (workers import it by name). ``started`` is called once the engine is up, just before
    the first job is handed out (a throughput measurement starts its clock there)."""
    if not jobs:
        return
    with open_session(engine) as session:
        yield from session.run(fn, jobs, started)


def in_order(results: Iterable[tuple[int, Any]]) -> Iterator[Any]:
    """The results of ``run`` or ``run_jobs`` in job order (those finished early wait here): for
    callers whose output must not depend on which worker was faster (expert data stops at the
    first N solved instances)."""
    waiting: dict[int, Any] = {}
    next_index = 0
    for index, result in results:
        waiting[index] = result
        while next_index in waiting:
            yield waiting.pop(next_index)
            next_index += 1
