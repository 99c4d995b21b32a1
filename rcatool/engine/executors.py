"""Where the units of a batch run: a local process pool or a Dask cluster.

Both executors take ``(key, argument)`` items and a callback
``on_done(key, result, error)``, where ``error`` is ``None`` or
``(kind, message)`` with kind ``crash`` (the worker process died) or
``internal``. A dead local worker breaks only its own slot.
"""

from __future__ import annotations

import os
import uuid
from collections import deque
from typing import Any, Callable, Iterable

from rcatool.errors import ConfigError

__all__ = ["LocalExecutor", "DaskExecutor", "OnDone", "make_executor"]

OnDone = Callable[[Any, Any, "tuple[str, str] | None"], None]


def _mp_context():
    import multiprocessing as mp
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        # the fork server imports the engine once; each worker forks from it
        ctx.set_forkserver_preload(["rcatool.engine.batch", "rcatool.engine.warmup"])
        return ctx
    return mp.get_context("spawn")


class LocalExecutor:
    """``jobs`` worker processes on this machine, one single-process pool per slot.

    A dead worker breaks only its own slot's pool: its unit is reported as a
    crash (with the exit code or signal) and the slot gets a fresh process.
    """

    def __init__(self, jobs: int):
        self.jobs = max(1, int(jobs))
        self._ctx = _mp_context()
        self._slots: list = [None] * self.jobs

    @property
    def workers(self) -> int:
        return self.jobs

    def _pool(self, i: int):
        from concurrent.futures import ProcessPoolExecutor
        if self._slots[i] is None:
            self._slots[i] = ProcessPoolExecutor(max_workers=1, mp_context=self._ctx)
        return self._slots[i]

    def map(self, fn, items: Iterable[tuple[Any, Any]], on_done: OnDone) -> None:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool
        pending = deque(items)
        inflight: dict = {}
        free = list(range(self.jobs))[::-1]
        try:
            while pending or inflight:
                while pending and free:
                    i = free.pop()
                    key, arg = pending.popleft()
                    pool = self._pool(i)
                    fut = pool.submit(fn, arg)
                    procs = list((getattr(pool, "_processes", None) or {}).values())
                    inflight[fut] = (i, key, procs)
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for fut in done:
                    i, key, procs = inflight.pop(fut)
                    free.append(i)
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        # the pool's manager thread reaps the dead worker: wait for it
                        # first, as a second thread polling the same forkserver process
                        # races it for the exit status and reads 255 instead
                        self._slots[i].shutdown(wait=True, cancel_futures=True)
                        self._slots[i] = None
                        msg = _death_message(procs)
                        on_done(key, None, ("crash", msg))
                    except Exception as exc:  # e.g. an unpicklable result: a bug
                        on_done(key, None, ("internal", f"internal error ({type(exc).__name__}: "
                                                         f"{exc})"))
                    else:
                        on_done(key, res, None)
        except BaseException:
            self.close(kill=True)
            raise

    def close(self, kill: bool = False) -> None:
        for i, pool in enumerate(self._slots):
            if pool is None:
                continue
            if kill:
                for p in list((getattr(pool, "_processes", None) or {}).values()):
                    try:
                        p.kill()
                    except Exception:
                        pass
            pool.shutdown(wait=not kill, cancel_futures=True)
            self._slots[i] = None


def _death_message(procs) -> str:
    import signal
    for p in procs:
        try:
            p.join(timeout=2.0)
        except Exception:
            continue
        code = p.exitcode
        if code is None:
            continue
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"worker process crashed (killed by {name}); the other units went on"
        return f"worker process crashed (exit code {code}); the other units went on"
    return "worker process crashed; the other units went on"


class DaskExecutor:
    """Units on a Dask cluster (``scheduler`` address), or a LocalCluster of ``jobs`` workers.

    Tasks are submitted with ``retries=2``; a unit whose workers keep dying
    (``KilledWorker``, after the scheduler's ``allowed-failures``) is reported
    as a crash. Inputs and the output directory must be on a file system that
    every worker sees under the same paths.
    """

    def __init__(self, scheduler: str | None = None, jobs: int | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--executor dask needs dask.distributed: "
                              "pip install 'rcatool[dask]'") from None
        self.cluster = None
        try:
            if scheduler:
                self.client = Client(scheduler, timeout="30s")
            else:
                self.cluster = LocalCluster(n_workers=max(1, jobs or os.cpu_count() or 1),
                                            threads_per_worker=1, processes=True,
                                            dashboard_address=None)
                self.client = Client(self.cluster)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot connect to the Dask scheduler {scheduler!r}: {exc}") from None

    @property
    def workers(self) -> int:
        try:
            return max(1, len(self.client.scheduler_info()["workers"]))
        except Exception:
            return 1

    def map(self, fn, items: Iterable[tuple[Any, Any]], on_done: OnDone) -> None:
        from distributed import as_completed
        try:
            from distributed import KilledWorker
        except ImportError:  # pragma: no cover
            from distributed.scheduler import KilledWorker
        run = uuid.uuid4().hex[:8]
        futs = {}
        for key, arg in items:
            fut = self.client.submit(fn, arg, key=f"rcatool-{fn.__name__}-{run}-{len(futs)}",
                                     pure=False, retries=2)
            futs[fut] = key
        try:
            for fut in as_completed(list(futs)):
                key = futs[fut]
                try:
                    res = fut.result()
                except KilledWorker as exc:
                    on_done(key, None, ("crash", f"worker process crashed repeatedly ({exc}); "
                                                 "the other units went on"))
                except Exception as exc:
                    on_done(key, None, ("internal", f"internal error ({type(exc).__name__}: "
                                                     f"{exc})"))
                else:
                    on_done(key, res, None)
                fut.release()
        except BaseException:
            for fut in futs:
                fut.cancel()
            raise

    def close(self, kill: bool = False) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def make_executor(kind: str, scheduler: str | None, jobs: int):
    """The executor called ``kind`` (``local`` or ``dask``)."""
    if kind == "dask":
        return DaskExecutor(scheduler, jobs)
    return LocalExecutor(jobs)
