"""Independent tasks on Dask (or serially), results in input order, with a progress bar.

Robot-agnostic: the sweeps (:mod:`robots.prosthesis.sweep`, :mod:`robots.prosthesis.robustness`)
hand :func:`run_tasks` a module-level function and its picklable inputs. By default the tasks
run on an embedded ``dask.distributed.LocalCluster`` (single-threaded worker processes on
127.0.0.1, dashboard disabled); ``scheduler`` uses an existing cluster (its workers must be
able to import this repository); ``serial`` runs them in this process.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from tqdm.auto import tqdm

from rbc.exceptions import ParameterError

#: Seconds to wait for an existing scheduler (``--scheduler``) before giving up.
CONNECT_TIMEOUT = 10.0


def run_tasks(
    fn: Callable,
    items: Sequence,
    *,
    scheduler: str | None = None,
    workers: int = 2,
    serial: bool = False,
    progress: bool = True,
    desc: str = "runs",
) -> list:
    """``[fn(item) for item in items]``, as Dask tasks, with a progress bar.

    Args:
        fn: A module-level (picklable) function of one item.
        items: The task inputs (picklable).
        scheduler: Address of an existing Dask scheduler; ``None`` starts an embedded
            ``LocalCluster`` with ``workers`` single-threaded worker processes on
            127.0.0.1 and no dashboard.
        workers: Worker processes of the embedded cluster, ≥ 1.
        serial: Run in this process instead (no Dask).
        progress: Show a tqdm bar over the completed tasks.
        desc: Label of the bar.

    Returns:
        The results in the order of ``items`` (an exception in a task is re-raised).

    Raises:
        ParameterError: ``workers`` < 1, or ``scheduler`` cannot be reached (see
            :func:`connect`).
    """
    items = list(items)
    if serial:
        return [fn(item) for item in tqdm(items, desc=desc, disable=not progress)]
    if workers < 1:
        raise ParameterError(f"workers must be >= 1, got {workers}")
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
    try:
        client = connect(Client, cluster if cluster is not None else scheduler, scheduler)
        with client:
            futures = [client.submit(fn, item, pure=False) for item in items]
            index = {f.key: k for k, f in enumerate(futures)}
            results: list = [None] * len(items)
            for future in tqdm(
                as_completed(futures), total=len(futures), desc=desc, disable=not progress
            ):
                results[index[future.key]] = future.result()
            return results
    finally:
        if cluster is not None:
            cluster.close()


def connect(client_class, target, scheduler: str | None):
    """``client_class(target)``; a scheduler that cannot be reached is an RbcError.

    Args:
        client_class: ``dask.distributed.Client`` (a parameter so that Dask is imported
            only when tasks are run on it).
        target: The embedded cluster, or the scheduler address.
        scheduler: The address the user gave (``--scheduler``), or ``None``.

    Raises:
        ParameterError: Naming ``--scheduler ADDRESS`` if ``scheduler`` is given and the
            connection fails (refused, unknown host or scheme, or no answer within
            :data:`CONNECT_TIMEOUT`).
    """
    if scheduler is None:
        return client_class(target)
    try:
        return client_class(target, timeout=CONNECT_TIMEOUT)
    except (OSError, ValueError, TimeoutError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ParameterError(
            f"--scheduler {scheduler!r}: cannot connect to the Dask scheduler ({reason}); "
            "give the address of a running scheduler (e.g. tcp://HOST:8786), or omit "
            "--scheduler for an embedded cluster"
        ) from exc
