"""Independent tasks carried out serially, over local processes or on a Dask distributed scheduler.

:func:`map_ordered` applies a picklable module-level function to every item and returns the results in the
items' order, whichever worker carried out which task and in whatever order they finished: a task that
draws its random numbers only from its own seed gives the same result everywhere, so parallel equals serial.
Local processes take tasks in small chunks (a few tasks per submission cut the overhead, small chunks keep
the load balanced and the progress moving); Dask gets one task per future through ``distributed.Client``.
"""

from __future__ import annotations

from typing import Callable

from .errors import NicaError


class ParallelError(NicaError):
    """The tasks cannot be sent where asked (bad worker count, no dask, unreachable scheduler)."""


def map_ordered(fn: Callable, items, *, workers: int = 1, dask: str | None = None,
                progress: Callable[[int, int], None] | None = None,
                on_result: Callable[[int, object], None] | None = None, dask_timeout_s: float = 10.0) -> list:
    """``[fn(item) for item in items]``, over ``workers`` local processes or the Dask scheduler at ``dask``
    (``tcp://host:8786``; needs the ``dask`` extra). ``progress(done, total)`` is called with 0 first and after
    every finished task; ``on_result(index, result)`` as each result arrives (in the calling process)."""
    items = list(items)
    total = len(items)
    if workers < 1:
        raise ParallelError(f"workers: expected a whole number >= 1, got {workers}")
    report = progress or (lambda done, total: None)
    arrived = on_result or (lambda index, result: None)
    report(0, total)
    if dask:
        return _map_dask(fn, items, dask, report, arrived, dask_timeout_s)
    results: list = [None] * total
    if workers == 1 or total <= 1:
        for i, item in enumerate(items):
            results[i] = fn(item)
            arrived(i, results[i])
            report(i + 1, total)
        return results
    from concurrent.futures import ProcessPoolExecutor, as_completed

    size = _chunk(total, workers)
    with ProcessPoolExecutor(max_workers=min(workers, total)) as pool:
        futures = {pool.submit(_apply_chunk, fn, items[i:i + size]): i for i in range(0, total, size)}
        done = 0
        for fut in as_completed(futures):
            start = futures[fut]
            chunk = fut.result()
            for k, result in enumerate(chunk):
                results[start + k] = result
                arrived(start + k, result)
            done += len(chunk)
            report(done, total)
    return results


def _chunk(total: int, workers: int) -> int:
    return max(1, min(8, total // (4 * workers)))


def _apply_chunk(fn, items):
    return [fn(item) for item in items]


def _map_dask(fn, items, address, report, arrived, timeout_s):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ParallelError("--dask needs the dask extra: pip install 'nica-mission[dask]'") from None
    try:
        client = Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as exc:
        raise ParallelError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
    try:
        futures = client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list = [None] * len(items)
        for done, fut in enumerate(as_completed(futures), start=1):
            i = index[fut.key]
            results[i] = fut.result()
            arrived(i, results[i])
            report(done, len(items))
        return results
    finally:
        client.close()
