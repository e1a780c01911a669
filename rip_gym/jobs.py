"""Layer 0: independent jobs run in this process, in a local pool of worker processes, or on Ray.

Comparisons (one job a policy and scenario) and training sweeps (one job a seed) hand
their jobs to [`run_jobs`][rip_gym.jobs.run_jobs] and get each result as it is finished, whatever the
backend, so that they can cache it at once. The backends:

``"local"`` (default)
    ``workers`` processes started with *spawn* (the parent may hold threads, torch's
    or the vector env's, whose locks a forked child would inherit held). One job runs
    in this process without a pool.
``"ray"``
    Ray tasks of one CPU each, on a local Ray instance of ``workers`` CPUs started for
    the run, or on the cluster at ``address`` (``"auto"``, ``"ray://host:10001"``);
    needs the ``ray`` extra, and on a cluster rip-gym installed on every node.

Every worker first calls ``setup(*setup_args)`` (e.g. to receive the parent's
run-time policy registrations). A worker ignores Ctrl-C and dies with its parent;
on Ctrl-C, SIGTERM or an error the remaining jobs are cancelled and the workers
killed at once, so an interrupted run keeps what was finished and no more.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from tqdm import tqdm

from rip_gym.extras import missing_extra
from rip_gym.signals import interrupts_held, sigterm_as_interrupt, worker_process

__all__ = ["BACKENDS", "BROKEN_POOL", "LOCAL_RAY_CONFIG", "run_jobs"]

BACKENDS = ("local", "ray")


def run_jobs(
    job: Callable[..., Any],
    arguments: Sequence[tuple[Any, ...]],
    workers: int = 2,
    backend: str = "local",
    address: str | None = None,
    setup: Callable[..., None] | None = None,
    setup_args: tuple[Any, ...] = (),
) -> Iterator[tuple[int, Any]]:
    """Run ``job(*arguments[i])`` for every i; yield ``(i, result)`` as each finishes.

    Parameters
    ----------
    job : callable
        A module-level function (workers import it by name).
    arguments : sequence of tuples
        The arguments of each job; picklable.
    workers : int
        Processes of the local pool, or CPUs of the local Ray instance.
    backend : {"local", "ray"}
    address : str or None
        A Ray cluster to connect to (``backend="ray"``); None starts a local instance.
    setup : callable or None
        Called in each worker (and in this process for an in-process run) before its
        first job, with `setup_args`.

    Raises
    ------
    ValueError
        For an unknown backend, ``workers < 1``, or an `address` without Ray.
    ImportError
        For ``backend="ray"`` without Ray installed (the message names the extra).
    RuntimeError
        If a local worker dies (`BROKEN_POOL` says the likely reasons).
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; allowed: {list(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if address is not None and backend != "ray":
        raise ValueError("an address is for backend='ray' only")
    with sigterm_as_interrupt():
        if backend == "ray":
            yield from _on_ray(job, arguments, workers, address, setup, setup_args)
        elif workers == 1 or len(arguments) <= 1:
            if setup is not None:
                setup(*setup_args)
            for i, args in enumerate(arguments):
                yield i, job(*args)
        else:
            yield from _on_pool(job, arguments, workers, setup, setup_args)


#: Why a worker died, as far as this process can tell: a spawned worker imports the main
#: module, and a script that runs its jobs at import starts them again in each worker.
BROKEN_POOL = (
    "a worker process died before its job finished; a script that runs jobs on workers > 1 must "
    "start them under `if __name__ == \"__main__\":` (each worker imports the main module), "
    "else the worker ran out of memory or was killed (workers=1 runs the jobs in this process)"
)


def _on_pool(job: Callable[..., Any], arguments: Sequence[tuple[Any, ...]], workers: int,
             setup: Callable[..., None] | None, setup_args: tuple[Any, ...]) -> Iterator[tuple[int, Any]]:  # fmt: skip
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(arguments)),
        initializer=_start_worker,
        initargs=(setup, setup_args),
        mp_context=multiprocessing.get_context("spawn"),
    )
    try:
        with interrupts_held():  # submit starts the workers
            futures = {pool.submit(job, *args): i for i, args in enumerate(arguments)}
        for future in as_completed(futures):
            yield futures[future], future.result()
    except BaseException as err:  # Ctrl-C, SIGTERM, a consumer that stops: no job is worth waiting for
        _stop(pool)
        if isinstance(err, BrokenProcessPool):
            raise RuntimeError(BROKEN_POOL) from None
        raise
    pool.shutdown()


def _start_worker(setup: Callable[..., None] | None, setup_args: tuple[Any, ...]) -> None:
    worker_process()
    # One core per worker: more BLAS/torch threads would only contend for the
    # cores and inflate the compute times measured.
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    # tqdm's own lock would be a named semaphore (a spawned worker's multiprocessing
    # makes them so), which a killed worker leaks and the resource tracker reports on
    # Ctrl-C; it serves only forked children, so the bars of a job (ILC's) need no more.
    tqdm.set_lock(threading.RLock())
    if setup is not None:
        setup(*setup_args)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Kill the workers now, not after their jobs: what is finished was handed on already."""
    processes = list((pool._processes or {}).values())  # no public way to terminate a pool
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.kill()
    for process in processes:
        process.join(timeout=5.0)


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise missing_extra("backend 'ray' needs Ray", "ray") from None
    return ray


def _ray_job(job: Callable[..., Any], args: tuple[Any, ...], setup: Callable[..., None] | None,
             setup_args: tuple[Any, ...]) -> Any:  # fmt: skip
    if setup is not None:  # cheap, and a Ray worker process may serve several runs
        setup(*setup_args)
    return job(*args)


#: Ray's settings for the local instance a run starts: its workers at the caller's priority, as
#: the local pool's are (Ray's default niceness, 15, starved them behind two CPU-bound processes:
#: a 2-seed SAC sweep took 193 s of wall time for 8 s of CPU, the local pool 17 s).
LOCAL_RAY_CONFIG = {"worker_niceness": 0}


def _on_ray(job: Callable[..., Any], arguments: Sequence[tuple[Any, ...]], workers: int, address: str | None,
            setup: Callable[..., None] | None, setup_args: tuple[Any, ...]) -> Iterator[tuple[int, Any]]:  # fmt: skip
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        local = {"num_cpus": workers, "_system_config": LOCAL_RAY_CONFIG} if address is None else {}
        ray.init(address=address, include_dashboard=False, log_to_driver=False, **local)
    remote = ray.remote(num_cpus=1, max_retries=0)(_ray_job)
    refs = {remote.remote(job, args, setup, setup_args): i for i, args in enumerate(arguments)}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield refs[done[0]], ray.get(done[0])
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
