"""Running chunks: serially, on local worker processes, or on a Dask cluster; resumably.

Each finished chunk is saved in a directory beside the output file (``FILE.h5.partial/``) before
it counts as done, so an interrupted run (Ctrl-C, a killed worker, a full disk) keeps its work and
``--resume`` computes only the missing chunks. The directory is removed once the final file has
been written (atomically, by the caller).
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import os
import pickle
import shutil
import tempfile
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from schedgen.config import Config, parse_config
from schedgen.envelope.trim import Progress
from schedgen.errors import SchedgenError
from schedgen.run.chunks import STAGES, Chunk, ChunkResult, compute_chunk

__all__ = ["ChunkStore", "execute", "default_workers"]

CACHE_VERSION = 1


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class ChunkStore:
    """Finished chunks of one run, one pickle file each, tagged with the config and stages.

    Parameters
    ----------
    directory : Path
        Where the chunk files live (created on first save).
    tag : str
        Identifies the work: config digest, stages and chunk size. Files with another tag are
        ignored (a changed config never resumes stale work).
    """

    def __init__(self, directory: Path, tag: str) -> None:
        self.directory, self.tag = Path(directory), tag

    def _path(self, chunk: Chunk) -> Path:
        return self.directory / f"chunk_{chunk.index:06d}.pkl"

    def load(self, chunk: Chunk) -> ChunkResult | None:
        """The saved result of ``chunk``, or None if absent, unreadable or from other work."""
        path = self._path(chunk)
        try:
            with path.open("rb") as fh:
                saved = pickle.load(fh)
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError):
            return None
        if not isinstance(saved, dict) or saved.get("tag") != self.tag or saved.get("version") != CACHE_VERSION:
            return None
        result = saved.get("result")
        return result if isinstance(result, ChunkResult) and result.chunk == chunk else None

    def save(self, result: ChunkResult) -> None:
        """Write one chunk atomically."""
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".chunk.", dir=self.directory)
            with os.fdopen(fd, "wb") as fh:
                pickle.dump({"version": CACHE_VERSION, "tag": self.tag, "result": result}, fh, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, self._path(result.chunk))
        except OSError as exc:
            with contextlib.suppress(OSError, UnboundLocalError):
                os.unlink(tmp)
            raise SchedgenError(
                f"output: cannot save finished work in '{self.directory}': {exc.strerror or exc}; "
                "the chunks saved so far are kept: free space and run again with --resume"
            ) from exc

    def count(self) -> int:
        """Number of chunk files present."""
        return len(list(self.directory.glob("chunk_*.pkl"))) if self.directory.is_dir() else 0

    def clear(self) -> None:
        """Remove the directory and everything in it."""
        shutil.rmtree(self.directory, ignore_errors=True)


# Worker side: the config is parsed once per process (the text travels, not the objects).
_CONFIGS: dict[tuple[str, str], Config] = {}


def _task(config_text: str, base_dir: str, chunk: Chunk, stages: tuple[str, ...]) -> ChunkResult:
    key = (config_text, base_dir)
    if key not in _CONFIGS:
        _CONFIGS.clear()
        _CONFIGS[key] = parse_config(config_text, Path(base_dir))
    with threadpool_limits(limits=1, user_api="blas"):
        return compute_chunk(_CONFIGS[key], chunk, stages)


@contextlib.contextmanager
def _dask_client(scheduler: str | None, workers: int) -> Iterator[Any]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise SchedgenError("dask: not installed; pip install 'schedgen[dask]' to use --dask or --scheduler") from exc
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise SchedgenError(f"--scheduler: cannot reach Dask scheduler '{scheduler}': {exc}") from exc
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
            r = store.load(c)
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
                finish(fut.result())
                if on_result is not None:
                    fut.release()  # streaming: the cluster need not keep the chunk either
    elif workers > 1 and len(todo) > 1:
        # fork: workers inherit the imported modules (casadi, scipy) instead of importing anew
        ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
            # A window of submitted chunks, refilled as they finish: a finished future holds its
            # result, so submitting everything at once would keep every chunk in memory.
            queue = iter(todo)
            pending: set[Any] = set()

            def submit(k: int) -> None:
                for c in itertools.islice(queue, k):
                    pending.add(pool.submit(_task, *args, c, stages))

            submit(4 * workers)
            try:
                while pending:
                    finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        pending.discard(fut)
                        finish(fut.result())
                    submit(len(finished))
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise
    else:
        # The per-point matrices are tiny: BLAS threads only contend (10x slower on 2 cores).
        with threadpool_limits(limits=1, user_api="blas"):
            for c in todo:
                finish(compute_chunk(config, c, stages))
    return ([] if on_result is not None else [results[c.index] for c in chunks]), resumed
