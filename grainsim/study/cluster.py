"""Scale-out: the sweep's cases on a Dask distributed cluster, one case per worker at a time.

The client keeps at most one case in flight per worker; each case runs
:func:`grainsim.study.measure.run_case`, which holds a process-wide lock, so
even a worker with several threads never runs two cases (and so never
launches Numba's parallel kernels from two threads) at once.  Any cluster
works, e.g. one started by ``dask-jobqueue`` on SLURM::

    from dask_jobqueue import SLURMCluster
    cluster = SLURMCluster(cores=16, processes=1, memory="64GB")
    cluster.scale(jobs=8)
    print(cluster.scheduler_address)      # then: grainsim compare --scheduler ADDRESS
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

from .cases import Case, GridVariant
from .errors import CaseFailedError, SchedulerError

__all__ = ["DEFAULT_SCHEDULER_TIMEOUT", "connect", "run_on_cluster"]

#: Seconds :func:`connect` waits for the scheduler (``--scheduler-timeout``).
DEFAULT_SCHEDULER_TIMEOUT = 5.0
#: How to get what ``--scheduler`` needs.
INSTALL_HINT = "pip install 'grainsim[dask]'"


@contextmanager
def _quiet_distributed():
    """Keep distributed's own log lines (tracebacks of failed connects) off the terminal."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def _tcp_endpoint(address: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp://`` (or scheme-less) address; None for other protocols."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme != "tcp":
        return None
    host, colon, port = rest.rpartition(":")
    if not colon or not port.isdigit():
        raise SchedulerError(f"Dask scheduler address {address!r} has no port; give it as "
                             f"tcp://HOST:PORT")
    return host.strip("[]") or "127.0.0.1", int(port)


def connect(address: str, timeout: float = DEFAULT_SCHEDULER_TIMEOUT) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address``, checked to answer.

    Run before anything is created: a missing ``distributed`` package or a
    scheduler that does not answer within ``timeout`` seconds is one
    :class:`SchedulerError` saying what failed.  A ``tcp://`` address is first
    asked who it is (:func:`_check_scheduler`), so that an unreachable host,
    or a port where something else answers, costs at most about ``timeout``
    and leaves no half-made client behind.

    Parameters
    ----------
    address : str
        Scheduler address, e.g. ``tcp://10.0.0.1:8786``.
    timeout : float
        Seconds to wait for it, > 0.

    Raises
    ------
    SchedulerError
    ValueError
        For a timeout that is not a positive finite number.
    """
    if isinstance(timeout, bool) or not (isinstance(timeout, (int, float))
                                         and math.isfinite(timeout) and timeout > 0):
        raise ValueError(f"scheduler timeout must be a positive number of seconds, got "
                         f"{timeout!r}")
    try:
        from distributed import Client
    except ImportError:
        raise SchedulerError(f"--scheduler needs Dask's 'distributed' package, which is not "
                             f"installed: {INSTALL_HINT}") from None
    endpoint = _tcp_endpoint(address)
    if endpoint is not None:
        _check_scheduler(address, endpoint, timeout)
    try:
        with _quiet_distributed():
            return Client(address, timeout=timeout, set_as_default=False)
    except Exception as error:  # noqa: BLE001 - whatever fails, the scheduler is unusable
        raise SchedulerError(f"cannot connect to the Dask scheduler at {address} within "
                             f"{timeout:g} s: {_reason(error)}") from None


def _reason(error: BaseException) -> str:
    if isinstance(error, (OSError, ValueError)) and str(error):
        return str(error)
    return f"what answers there is not a Dask scheduler ({type(error).__name__})"


async def _identity(address: str, timeout: float) -> Any:
    """The scheduler's answer to ``identity`` (Dask's own handshake, then one message)."""
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await asyncio.wait_for(comm.read(), timeout)
    finally:
        comm.abort()


def _check_scheduler(address: str, endpoint: tuple[str, int], timeout: float) -> None:
    """Raise :class:`SchedulerError` unless a Dask scheduler answers at ``address`` in time.

    A plain socket first (an unreachable host costs at most ``timeout``), then
    Dask's handshake and an ``identity`` request, in a thread of its own (so
    that it works beside a running event loop, e.g. in Jupyter).  No
    ``Client`` is made before this succeeds: a client that fails to connect
    prints tracebacks of its own when it is collected.
    """
    try:
        socket.create_connection(endpoint, timeout=timeout).close()
    except OSError as error:
        reason = "no answer" if isinstance(error, TimeoutError) else \
            (error.strerror or str(error))
        raise SchedulerError(f"cannot reach the Dask scheduler at {address} within "
                             f"{timeout:g} s: {reason}") from None

    def ask() -> Any:
        return asyncio.run(asyncio.wait_for(_identity(address, timeout), 2 * timeout))

    try:
        with _quiet_distributed(), ThreadPoolExecutor(1) as pool:
            identity = pool.submit(ask).result()
    except Exception as error:  # noqa: BLE001 - any failure: it is no usable scheduler
        raise SchedulerError(f"cannot connect to the Dask scheduler at {address} within "
                             f"{timeout:g} s: {_reason(error)}") from None
    if not (isinstance(identity, dict) and identity.get("type") == "Scheduler"):
        raise SchedulerError(f"{address} answers, but not as a Dask scheduler (is it a "
                             f"worker's or the dashboard's port?)")


def _worker_count(client) -> int:
    return max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))


def run_on_cluster(client: Any, cases: list[Case], variants: list[GridVariant], threads: int,
                   record: Callable[[Case, list[dict]], bool],
                   run: Callable[[Case, list[GridVariant], int], list[dict]]) -> None:
    """Run ``cases`` on the cluster of ``client``; ``record`` each case's rows as it ends.

    Parameters
    ----------
    client : distributed.Client
        From :func:`connect`; left open.
    cases : list of Case
    variants : list of GridVariant
    threads : int
        Numba threads per case (0: all cores of the worker).
    record : callable
        Called in this process with ``(case, rows)`` for each finished case;
        returns False to stop the sweep (a contact mismatch).
    run : callable
        The case runner sent to the workers.

    Raises
    ------
    CaseFailedError
        After every other case has run, if some cases failed (a killed worker,
        an exception); their ids are named and ``--resume`` reruns them.
    """
    from distributed import as_completed

    failures: list[tuple[Case, BaseException]] = []
    queue = list(cases)
    in_flight = {}
    completed = as_completed(loop=client.loop)

    def submit_more() -> None:
        while queue and len(in_flight) < _worker_count(client):
            case = queue.pop(0)
            future = client.submit(run, case, variants, threads, pure=False,
                                   key=f"grainsim-case-{case.case_id}-{case.index}",
                                   retries=0)
            in_flight[future] = case
            completed.add(future)

    submit_more()
    try:
        for future in completed:
            case = in_flight.pop(future)
            try:
                rows = future.result()
            except Exception as error:  # noqa: BLE001 - reported below, sweep goes on
                failures.append((case, error))
            else:
                if not record(case, rows):
                    queue.clear()
            submit_more()
    finally:
        for future in in_flight:
            future.cancel()
    if failures:
        names = ", ".join(f"{c.case_id} ({type(e).__name__}: {e})" for c, e in failures[:5])
        raise CaseFailedError(f"{len(failures)} case(s) failed on the cluster: {names}; the "
                              f"finished rows are kept, rerun with --resume")
