"""Running chunks: serially, on local worker processes, or on a Dask cluster; resumably.

Each finished chunk is saved in a directory beside the output file (``FILE.h5.partial/``, one
checksummed data-only file per chunk: :mod:`schedgen.run.store`) before it counts as done, so an interrupted run (Ctrl-C, a killed worker, a full disk) keeps its work and
``--resume`` computes only the missing chunks. The directory is removed once the final file has
been written (atomically, by the caller).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from threadpoolctl import threadpool_limits

from schedgen.config import Config, parse_config
from schedgen.envelope.trim import Progress
from schedgen.errors import SchedgenError
from schedgen.run.chunks import STAGES, Chunk, ChunkResult, compute_chunk
from schedgen.run.store import ChunkStore, work_tag
from schedgen.signals import deferred, worker_init

if TYPE_CHECKING:
    from concurrent.futures import ProcessPoolExecutor

__all__ = ["ChunkStore", "work_tag", "execute", "default_workers", "broken_pool"]


def broken_pool(exc: BaseException) -> bool:
    """Whether ``exc`` is ``concurrent.futures``' ``BrokenProcessPool`` (a worker process died).

    Only a process pool raises it, so the module is looked up, not imported: a run in one
    process never imports ``concurrent.futures.process`` and ``multiprocessing`` (~10 ms).
    """
    module = sys.modules.get("concurrent.futures.process")
    return module is not None and isinstance(exc, module.BrokenProcessPool)

def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


# Worker side: the config is parsed once per process (the text travels, not the objects).
_CONFIGS: dict[tuple[str, str], Config] = {}


def _task(config_text: str, base_dir: str, chunk: Chunk, stages: tuple[str, ...]) -> ChunkResult:
    key = (config_text, base_dir)
    if key not in _CONFIGS:
        _CONFIGS.clear()
        _CONFIGS[key] = parse_config(config_text, Path(base_dir))
    with threadpool_limits(limits=1, user_api="blas"):
        return compute_chunk(_CONFIGS[key], chunk, stages)


def _result(get: Any) -> ChunkResult:
    """``get()``; an unexpected exception of a chunk (a user model failing while it is evaluated,
    say) becomes one :class:`SchedgenError` line; the chunks finished so far stay saved."""
    try:
        return get()
    except (SchedgenError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001
        if broken_pool(exc):
            raise
        text = " ".join(str(exc).split())[:500]
        raise SchedgenError(f"run: computing a chunk failed: {type(exc).__name__}: {text}; the chunks finished "
                            "so far are kept (--resume)") from exc


def _stop_workers(pool: ProcessPoolExecutor, futures: list[Any]) -> None:
    """Terminate the pool's worker processes (on an interrupt or an error in the parent).

    The pool then breaks and fails its pending futures itself; cancelling them as well would race
    with it (CPython raises InvalidStateError in its management thread), so futures are only
    cancelled when the processes cannot be reached.
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    if not procs:
        for fut in futures:
            fut.cancel()
        return
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(timeout=5)
    # A worker killed while sending its result leaves half a message in the result pipe, and the
    # pool's manager thread then blocks in recv() for the rest: shutdown() would wait forever.
    # With the workers gone the parent holds the pipe's last write end; closing it turns that
    # read into EOF, which the manager handles as a broken pool and ends.
    writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
    if writer is not None:
        with contextlib.suppress(Exception):
            writer.close()


@contextlib.contextmanager
def _dask_client(scheduler: str | None, workers: int) -> Iterator[Any]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise SchedgenError("dask: not installed; pip install 'schedgen[dask]' to use --dask or --scheduler") from exc
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except Exception as exc:  # noqa: BLE001 - bad address (ValueError), unreachable (OSError, TimeoutError) ...
            text = " ".join(str(exc).split()) or type(exc).__name__
            raise SchedgenError(f"--scheduler: cannot use Dask scheduler '{scheduler}': {text} "
                                "(expected an address such as tcp://host:8786)") from None
        with client:
            yield client
    else:
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            yield client


def execute(
    config: Config,
    chunks: list[Chunk],
    stages: tuple[str, ...] = STAGES,
    workers: int = 1,
    progress: Progress | None = None,
    store: ChunkStore | None = None,
    dask: bool = False,
    scheduler: str | None = None,
    on_result: Callable[[ChunkResult], None] | None = None,
) -> tuple[list[ChunkResult], int]:
    """Compute every chunk (those already in ``store`` are loaded instead).

    Parameters
    ----------
    config : Config
    chunks : list of Chunk
    stages : tuple of str
        Stages to run in each chunk.
    workers : int
        Local worker processes (1: in this process). With ``dask``, the local cluster size.
    progress : callable, optional
        ``progress(done_points, total_points)``.
    store : ChunkStore, optional
        Saves each finished chunk and supplies the ones finished earlier (resume).
    dask, scheduler : bool, str
        Run on a local Dask cluster, or on the cluster at ``scheduler``.
    on_result : callable, optional
        Streaming: called with each chunk's result as it is finished (or loaded from ``store``);
        results are then not kept and the returned list is empty.

    Returns
    -------
    results : list of ChunkResult
        In chunk order.
    resumed : int
        How many chunks came from ``store``.
    """
    total = sum(len(c.points(config.shape)) for c in chunks)
    results: dict[int, ChunkResult] = {}
    have: set[int] = set()
    done = 0
    if store is not None:
        for c in chunks:
            r = store.load(c, config.shape, config, stages)
            if r is not None:
                have.add(c.index)
                done += len(r.points)
                if on_result is None:
                    results[c.index] = r
                else:
                    on_result(r)
    resumed = len(have)
    todo = [c for c in chunks if c.index not in have]

    def finish(r: ChunkResult) -> None:
        nonlocal done
        with deferred():  # a chunk file or the streamed output is never cut half-way
            if store is not None:
                store.save(r)
            if on_result is None:
                results[r.chunk.index] = r
            else:
                on_result(r)
            done += len(r.points)
        if progress:
            progress(done, total)

    if progress:
        progress(done, total)
    args = (config.text, str(config.base_dir))
    if dask or scheduler:
        with _dask_client(scheduler, workers) as client:
            from dask.distributed import as_completed as dask_completed

            futures = [client.submit(_task, *args, c, stages, pure=False) for c in todo]
            for fut in dask_completed(futures):
                finish(_result(fut.result))
                if on_result is not None:
                    fut.release()  # streaming: the cluster need not keep the chunk either
    elif workers > 1 and len(todo) > 1:
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        # fork: workers inherit the imported modules (casadi, scipy) instead of importing anew
        ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
        # workers die with the parent (SIGKILL included) and take SIGTERM's default action
        pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx,
                                   initializer=worker_init, initargs=(os.getpid(),))
        # A window of submitted chunks, refilled as they finish: a finished future holds its
        # result, so submitting everything at once would keep every chunk in memory.
        queue = iter(todo)
        pending: set[Any] = set()

        def submit(k: int) -> None:
            for c in itertools.islice(queue, k):
                pending.add(pool.submit(_task, *args, c, stages))

        def stop() -> None:
            _stop_workers(pool, list(pending))  # do not wait for running chunks: finished ones are saved
            # the workers are gone: drop what is queued and let the pool's manager thread end now
            # (leaving it to the interpreter's exit hook raced with its closed wake-up pipe)
            pool.shutdown(wait=True, cancel_futures=True)

        # Ctrl-C/SIGTERM are held while the pool is driven (an exception landing inside
        # concurrent.futures can leave its locks taken) and polled here; leaving the block
        # delivers them once the workers are stopped.
        with deferred() as interrupted:
            try:
                submit(4 * workers)
                while pending and not interrupted:
                    finished, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        pending.discard(fut)
                        finish(_result(fut.result))
                    submit(len(finished))
            except BaseException:
                stop()
                raise
            if interrupted:
                stop()
            else:
                pool.shutdown(wait=True)
    else:
        # The per-point matrices are tiny: BLAS threads only contend (10x slower on 2 cores).
        with threadpool_limits(limits=1, user_api="blas"):
            for c in todo:
                # in this process the stages of a chunk report too: a one-chunk run does not jump 0 -> all
                def partial(fraction: float, base: int = done, n: int = len(c.points(config.shape))) -> None:
                    if progress and fraction < 1.0:
                        progress(base + int(fraction * n), total)

                finish(_result(lambda: compute_chunk(config, c, stages, on_stage=partial)))
    return ([] if on_result is not None else [results[c.index] for c in chunks]), resumed
