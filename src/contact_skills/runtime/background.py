"""Work that runs beside the caller's: in a process of its own, or in a thread of this process,
reporting progress as it goes and one outcome at its end.

:class:`BackgroundProcess` runs a function in a process of its own (the executors' start
method, :meth:`~contact_skills.runtime.executor.ProcessExecutor.start_method`). The function
gets a progress callback that any process below it may call (:class:`QueueProgress`, over a
manager's queue); a thread of the process passes the calls on over a pipe, and a thread of the
caller's process hands them to the caller's ``progress``. At the end the process sends its
outcome: its value with the CPU-seconds of its process tree, or the traceback of what failed.
Terminating it (:meth:`BackgroundProcess.close`) raises ``KeyboardInterrupt`` in it, so that it
leaves through its executors' exits, which end their processes, instead of dying with them
still at work.

:class:`BackgroundThread` runs a function in a thread of this process with an event that
:meth:`BackgroundThread.close` sets, for work that waits on others (the tasks of a cluster)
rather than computing: the function returns when it sees the event, and the outcome says
``interrupted``.

Both are driven the same way: :meth:`wait` for the value (``RuntimeError`` with the failure's
traceback if it failed), :meth:`close` to stop the work early.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["BackgroundProcess", "BackgroundThread", "Progress", "QueueProgress"]

Progress = Callable[[str, int, int], None]
"""``progress(label, done, total)``."""

_Outcome = tuple[str, Any]
"""``("ok", value)`` or ``("error", what failed)``."""


@dataclass(frozen=True)
class QueueProgress:
    """A progress callback that puts its calls on ``queue`` (a manager's queue proxy): it pickles,
    so jobs in processes of their own report through it."""

    queue: Any

    def __call__(self, label: str, done: int, total: int) -> None:
        self.queue.put((label, done, total))


def _result(outcome: _Outcome, what: str) -> Any:
    """The value of an ``("ok", value)`` outcome; else ``RuntimeError`` naming ``what``."""
    status, value = outcome
    if status != "ok":
        raise RuntimeError(f"{what} failed: {value}")
    return value


def _serve(target: Callable[[Progress], Any], pipe: Any) -> None:
    """The body of :class:`BackgroundProcess`'s process: ``target`` run with a
    :class:`QueueProgress`, whose calls a thread sends on ``pipe`` as ``("progress", (label,
    done, total))``; at the end ``("ok", (CPU-seconds of the process tree, value))``, or
    ``("error", traceback)`` (``"interrupted"`` after SIGTERM)."""
    import signal
    from multiprocessing.managers import SyncManager

    from contact_skills.runtime.executor import default_sigterm, process_tree_cpu_seconds

    def interrupt(*_: object) -> None:
        raise KeyboardInterrupt

    # close() terminates this process: leave through the executors' exits, which end their
    # processes (the processes started here take the default back, so that they end when they
    # are terminated)
    signal.signal(signal.SIGTERM, interrupt)
    lock = threading.Lock()

    def send(message: _Outcome) -> None:
        with lock:  # a connection is not safe for two threads sending at once
            pipe.send(message)

    def relay(queue: Any) -> None:
        while (item := queue.get()) is not None:
            send(("progress", item))

    try:
        manager = SyncManager()
        manager.start(default_sigterm)
        with manager:
            queue = manager.Queue()
            relaying = threading.Thread(target=relay, args=(queue,), daemon=True,
                                        name="background-progress")
            relaying.start()
            try:
                value = target(QueueProgress(queue))
            finally:
                queue.put(None)
                relaying.join(10)
        send(("ok", (process_tree_cpu_seconds(), value)))
    except KeyboardInterrupt:
        send(("error", "interrupted"))
    except BaseException:
        send(("error", traceback.format_exc()))


class BackgroundProcess:
    """``target(progress)`` in a process called ``name`` (module docstring), started at once; its
    progress reaches ``progress`` from a thread of this process, so that must be thread-safe.
    ``what`` names the work in the error of a failure. ``target`` and its value must pickle."""

    def __init__(self, target: Callable[[Progress], Any], progress: Progress, *, name: str,
                 what: str) -> None:
        import multiprocessing

        from contact_skills.runtime.executor import ProcessExecutor

        self.what = what
        self._outcome: _Outcome = ("error", "no outcome")
        ctx = multiprocessing.get_context(ProcessExecutor.start_method())
        receiver, sender = ctx.Pipe(duplex=False)
        # not a daemon: the work may start processes of its own
        self._process = ctx.Process(target=_serve, name=name, args=(target, sender))
        self._process.start()
        sender.close()
        self._relay = threading.Thread(target=self._relay_progress, args=(receiver, progress),
                                       name=f"{name}-progress", daemon=True)
        self._relay.start()

    @property
    def pid(self) -> int | None:
        """The process's id."""
        return self._process.pid

    def _relay_progress(self, receiver: Any, progress: Progress) -> None:
        """Pass the process's progress on until its outcome (or its end) arrives."""
        while True:
            try:
                kind, value = receiver.recv()
            except EOFError:
                self._outcome = ("error", "the process ended with exit code "
                                          f"{self._process.exitcode}")
                return
            if kind != "progress":
                self._outcome = (kind, value)
                return
            progress(*value)

    def wait(self) -> tuple[float, Any]:
        """Block until the process has ended; returns the CPU-seconds of its process tree and
        ``target``'s value.

        Raises
        ------
        RuntimeError
            If ``target`` failed, with its traceback.
        """
        self._relay.join()
        self._process.join()
        return _result(self._outcome, self.what)

    def close(self) -> None:
        """Stop the process if it still runs."""
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(10)


class BackgroundThread:
    """``target(stop)`` in a thread called ``name`` (module docstring), started at once: ``stop``
    is the event :meth:`close` sets. ``what`` names the work in the error of a failure."""

    def __init__(self, target: Callable[[threading.Event], Any], *, name: str,
                 what: str) -> None:
        self.what = what
        self._outcome: _Outcome = ("error", "no outcome")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(target,), name=name,
                                        daemon=True)
        self._thread.start()

    def _run(self, target: Callable[[threading.Event], Any]) -> None:
        try:
            value = target(self._stop)
            self._outcome = ("error", "interrupted") if self._stop.is_set() else ("ok", value)
        except BaseException:  # noqa: BLE001 (the outcome carries it to wait)
            self._outcome = ("error", traceback.format_exc())

    def wait(self) -> Any:
        """Block until ``target`` has returned; returns its value.

        Raises
        ------
        RuntimeError
            If ``target`` failed, with its traceback, or was stopped.
        """
        self._thread.join()
        return _result(self._outcome, self.what)

    def close(self) -> None:
        """Set the stop event and give ``target`` a minute to see it (and finish what it was
        doing)."""
        self._stop.set()
        self._thread.join(60)
