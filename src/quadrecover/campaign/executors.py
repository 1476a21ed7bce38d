"""Where throws run: in this process, in local worker processes, or on a Dask cluster.

Every executor takes the flight function ``fly(index) -> row`` (picklable) and an iterable
of indices, and yields rows as they finish, in any order; the store's primary key and the
determinism of ``fly`` make the order irrelevant. At most ``window`` throws are in flight,
so a million-throw campaign never holds a million futures.
"""

from __future__ import annotations

import os
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

Fly = Callable[[int], dict]


def guarded(fly: Fly, index: int) -> dict:
    """fly(index), with an ordinary exception turned into an error row (the campaign goes on)."""
    try:
        row = fly(index)
    except Exception as exc:
        return {
            "idx": int(index),
            "outcome": "error",
            "success": 0,
            "failure_class": f"exception_{type(exc).__name__}",
            "error": f"{type(exc).__name__}: {exc}"[:500],
            "traceback": traceback.format_exc(limit=5)[-2000:],
        }
    if int(row.get("idx", -1)) != int(index):
        raise RuntimeError(f"flight function returned idx {row.get('idx')} for throw {index}")
    return row


def _die_with_parent(parent: int) -> None:
    """Worker initializer: end this worker when the campaign process is gone (SIGKILL of
    the parent included), instead of idling forever. Linux: the kernel's parent-death
    signal; elsewhere, and as a second line, a thread that watches the parent's pid."""
    import ctypes
    import signal
    import sys
    import threading
    import time

    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def default_workers() -> int:
    return os.cpu_count() or 1


class SerialExecutor:
    """Runs every throw in this process, in index order (workers = 1)."""

    name = "serial"

    def run(self, fly: Fly, indices: Iterable[int]) -> Iterator[dict]:
        for i in indices:
            yield guarded(fly, i)

    def close(self) -> None:
        pass


class ProcessExecutor:
    """Local worker processes (concurrent.futures.ProcessPoolExecutor)."""

    name = "processes"

    def __init__(self, workers: int, window: int | None = None):
        self.workers = workers
        self.window = window or 4 * workers
        self._pool = ProcessPoolExecutor(
            max_workers=workers, initializer=_die_with_parent, initargs=(os.getpid(),)
        )

    def run(self, fly: Fly, indices: Iterable[int]) -> Iterator[dict]:
        it = iter(indices)
        running = set()
        try:
            for i in it:
                running.add(self._pool.submit(guarded, fly, i))
                if len(running) >= self.window:
                    done, running = wait(running, return_when=FIRST_COMPLETED)
                    for f in sorted(done, key=id):
                        yield f.result()
            while running:
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for f in sorted(done, key=id):
                    yield f.result()
        finally:
            for f in running:
                f.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A dask.distributed cluster: ``Client(address)``; the flight function is sent once."""

    name = "dask"

    def __init__(self, address: str, window: int | None = None):
        from dask.distributed import Client

        self._client = Client(address)
        n = sum(self._client.nthreads().values()) or 1
        self.workers = n
        self.window = window or 4 * n

    def run(self, fly: Fly, indices: Iterable[int]) -> Iterator[dict]:
        from dask.distributed import as_completed

        client = self._client
        [fly_remote] = client.scatter([fly], broadcast=True)
        it = iter(indices)
        first = [
            client.submit(guarded, fly_remote, i, pure=False) for _, i in zip(range(self.window), it)
        ]  # range first: zip must not swallow an index
        pending = as_completed(first)
        try:
            for future in pending:
                row = future.result()
                future.release()
                for i in it:
                    pending.add(client.submit(guarded, fly_remote, i, pure=False))
                    break
                yield row
        finally:
            for f in list(getattr(pending, "futures", ())):
                f.cancel()

    def close(self) -> None:
        self._client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None):
    if scheduler:
        return DaskExecutor(scheduler)
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers)
