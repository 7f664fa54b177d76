"""Trials on a Ray cluster: :class:`RayExecutor`, the :class:`Executor` interface over Ray tasks.

Every job is one Ray task (a trial, a training run): the cluster's scheduler places it on any node
with a free CPU, and its result comes back as soon as it finishes. Results are the process pool's,
bit for bit: a trial depends only on its ``(seed, trial)`` and the job's contents, and the job
and its result cross process boundaries by pickling in both executors. The result travels as a
pickle of its own (``bytes``) rather than as a Ray object, because Ray hands numpy arrays back as
read-only views into its shared-memory store, pinned while referenced; unpickled in the driver
they are ordinary arrays, as the process pool's are.

Ray keeps its worker processes between tasks, so a worker imports MuJoCo, compiles (or loads from
numba's on-disk cache) the kernels and loads a policy (:func:`contact_skills.rl.policy.load_policy`)
once, not once per trial. Tasks are spread over the nodes (``"SPREAD"``) rather than packed on
the first: a trial is seconds of one CPU and at most a megabyte of arguments, and the first node
to have a worker must not be given everything while the others warm up. At most ``2 x`` the
cluster's CPUs tasks are in flight at a time: every job carries its DMP (1 MB at 10,000 basis
functions), and submitting hundreds at once would fill the object store; an interrupted run
cancels only those.

A caller may ask more of a job (:meth:`RayExecutor.imap_unordered`): ``cpus`` CPUs reserved
per task (a SAC training's learner and environment), at most those of the cluster's largest node
(a task asking more than any node has would wait forever); a ``window`` of jobs in flight other
than ``2 x`` the CPUs (the trainings that run at once); and a ``stop`` event, polled while it
waits, so that another thread can end a run whose results a thread of its own consumes (a
generator running in one thread cannot be closed from another).

Without an address, Ray starts a private local instance (``address="local"``: never another
user's cluster on this machine, whatever ``RAY_ADDRESS`` says) with ``num_cpus`` CPUs, and shuts
it down on :meth:`RayExecutor.close`. With an address (``"HOST:PORT"`` of a head started by
``ray start --head``, ``"ray://HOST:10001"`` with Ray Client, ``ray[client]``, or ``"auto"``: the
cluster ``ray start`` left on this machine) it connects to that cluster, failing at once if
nothing answers there (``ray.init`` would retry for minutes), and only disconnects at the end.
Every node must have this package installed (the same version), and the files a job names (a
policy checkpoint) must be where the job says: on a cluster of several machines, a shared file
system.

Ray is an optional extra: it is imported when an executor first runs, and its absence is an
:class:`~contact_skills.core.extras.MissingExtra` error that says how to install it.
"""

from __future__ import annotations

import pickle
import socket
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from contact_skills.core.extras import MissingExtra
from contact_skills.runtime.executor import Executor

__all__ = ["RayExecutor", "import_ray"]

J = TypeVar("J")
R = TypeVar("R")

INSTALL_HINT = 'pip install -e ".[ray]"'


def import_ray():
    """The ``ray`` module, or :class:`MissingExtra` naming the ``ray`` extra."""
    try:
        import ray
    except ImportError as e:
        raise MissingExtra(f"the Ray executor needs Ray, which is not installed ({e}); install "
                           f"the extra: {INSTALL_HINT}") from None
    return ray


def check_reachable(address: str, timeout: float = 5.0) -> None:
    """A :class:`ConnectionError` unless something listens at ``address`` (``HOST:PORT`` or
    ``ray://HOST:PORT``): ``ray.init`` would retry a dead address for minutes."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"a Ray address is HOST:PORT (or ray://HOST:PORT), got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise ConnectionError(f"no Ray cluster answers at {address} ({e}); start one with "
                              "'ray start --head' or check the address") from None


def _call(fn: Callable[[Any], Any], job: Any) -> bytes:
    """The task body: ``fn(job)``, pickled (module docstring: why not a Ray object)."""
    return pickle.dumps(fn(job), protocol=pickle.HIGHEST_PROTOCOL)


class RayExecutor(Executor):
    """Jobs as Ray tasks, on a local instance or the cluster at ``address`` (module docstring).

    Parameters
    ----------
    address
        ``None``: start a local Ray instance; else the address of a running cluster.
    num_cpus
        CPUs of the local instance (default: all of this machine's); must be ``None`` with an
        address, where the cluster's nodes say how many CPUs they have.
    """

    def __init__(self, address: str | None = None, *, num_cpus: int | None = None) -> None:
        if address is not None and not str(address).strip():
            raise ValueError("a Ray address must not be empty; give None to start Ray locally")
        if num_cpus is not None and address is not None:
            raise ValueError("num_cpus sets the size of a local Ray instance; a cluster at "
                             f"{address} has its own")
        if num_cpus is not None and num_cpus < 1:
            raise ValueError(f"need at least one CPU, got {num_cpus}")
        self.address = None if address is None else str(address).strip()
        self.num_cpus = num_cpus
        self._ray = None
        self._owner = False
        self._remote = None

    def __repr__(self) -> str:
        where = "local" if self.address is None else self.address
        return f"RayExecutor({where!r})"

    def _connect(self):
        """``ray``, initialised: connected to the cluster or a local instance started now."""
        if self._ray is not None:
            return self._ray
        ray = import_ray()
        if self.address not in (None, "auto"):  # "auto": the cluster `ray start` left here
            check_reachable(self.address)
        if ray.is_initialized():  # by the caller (a notebook, a test): use it, leave it running
            connected = ray.get_runtime_context().gcs_address
            if self.address not in (None, "auto") and self.address != connected:
                raise ValueError(f"Ray is already connected to {connected}, not {self.address}")
            self._owner = False
        elif self.address is None:
            ray.init(address="local", num_cpus=self.num_cpus, include_dashboard=False,
                     logging_level="warning")
            self._owner = True
        else:
            try:
                ray.init(address=self.address, logging_level="warning")
            except (ConnectionError, RuntimeError) as e:
                raise ConnectionError(f"cannot connect to the Ray cluster at {self.address}: "
                                      f"{e}") from None
            self._owner = True
        self._ray = ray
        self._remote = ray.remote(num_cpus=1, scheduling_strategy="SPREAD")(_call)
        return ray

    def cpus(self) -> int:
        """CPUs of the cluster (connecting first if needed)."""
        return max(1, int(self._connect().cluster_resources().get("CPU", 1)))

    def node_cpus(self) -> int:
        """CPUs of the cluster's largest live node: the most one task can reserve."""
        nodes = [n for n in self._connect().nodes() if n.get("Alive")]
        return max([1, *(int(n.get("Resources", {}).get("CPU", 0)) for n in nodes)])

    def imap_unordered(self, fn: Callable[[J], R], jobs: Iterable[J], *, cpus: int = 1,
                       window: int | None = None, stop: threading.Event | None = None
                       ) -> Iterator[R]:
        """``fn(job)`` for every job as a task, in completion order (module docstring).

        ``cpus``: CPUs each task reserves (at most :meth:`node_cpus`); ``window``: tasks in
        flight at a time (default twice the cluster's CPUs); ``stop``: once set, the results end
        within half a second and the tasks in flight are cancelled.
        """
        ray = self._connect()
        if cpus < 1 or (window is not None and window < 1):
            raise ValueError(f"need cpus >= 1 and window >= 1, got {cpus} and {window}")
        remote = self._remote if cpus == 1 else self._remote.options(
            num_cpus=min(int(cpus), self.node_cpus()))
        pending = iter(list(jobs))
        in_flight: list[Any] = []
        window = window or 2 * self.cpus()

        def first_done() -> Any:
            """The next finished task (``None``: stopped)."""
            nonlocal in_flight
            while True:
                ready, in_flight = ray.wait(in_flight, num_returns=1,
                                            timeout=None if stop is None else 0.5)
                if ready:
                    return ready[0]
                if stop is not None and stop.is_set():
                    return None

        try:
            for job in pending:
                if stop is not None and stop.is_set():
                    return
                in_flight.append(remote.remote(fn, job))
                if len(in_flight) < window:
                    continue
                if (ref := first_done()) is None:
                    return
                yield pickle.loads(ray.get(ref))
            while in_flight:
                if (ref := first_done()) is None:
                    return
                yield pickle.loads(ray.get(ref))
        finally:  # an interruption (or a failed job) leaves no task behind
            for ref in in_flight:
                # force: end the worker process; a polite cancel (KeyboardInterrupt in the task)
                # was seen to leave a long task running on a loaded machine
                ray.cancel(ref, force=True)

    def close(self) -> None:
        """Shut the local instance down, or disconnect from the cluster (not if the caller had
        initialised Ray)."""
        if self._ray is not None and self._owner:
            self._ray.shutdown()
        self._ray, self._remote, self._owner = None, None, False
