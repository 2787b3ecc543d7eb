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

from collections.abc import Callable

from .cases import Case, GridVariant
from .errors import CaseFailedError


def _worker_count(client) -> int:
    return max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))


def run_on_cluster(address: str, cases: list[Case], variants: list[GridVariant], threads: int,
                   record: Callable[[Case, list[dict]], bool],
                   run: Callable[[Case, list[GridVariant], int], list[dict]]) -> None:
    """Run ``cases`` on the cluster at ``address``; ``record`` each case's rows as it ends.

    Parameters
    ----------
    address : str
        Scheduler address, e.g. ``tcp://10.0.0.1:8786``.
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
    from distributed import Client, as_completed

    failures: list[tuple[Case, BaseException]] = []
    with Client(address, timeout="30s") as client:
        queue = list(cases)
        in_flight = {}
        completed = as_completed()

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
