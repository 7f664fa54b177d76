"""Persistence beside the SQLite store: files written atomically, DMP files, episodes as rows.

Files
-----
Every file is written to a temporary name in its folder, flushed and renamed into place
(:func:`atomic_write`), so an interruption (``kill -9`` included) leaves the previous file or
the new one, never a torn one. A DMP file (:func:`save_dmp`, :func:`load_dmp`) holds exactly the
bytes the store keeps for a DMP (:func:`contact_skills.storage.store.dmp_arrays_to_blob`): one
format, whether the DMP is in a database, a training run's folder or the default-DMP cache.

Episodes
--------
One trial becomes one row of the store's ``episodes`` table (:mod:`contact_skills.storage.store`):

- columns: ``dmp_id``, ``policy_id`` (``None`` for a fixed stiffness), ``task``, ``trial``,
  ``seed``, ``outcome`` (finished | terminated | error), ``reason`` (the state element that
  terminated it, e.g. ``"Fz"``, or the libfranka error; ``""`` when finished), ``success``,
  ``stiffness`` (the (6,) ``K = diag(K^p, K^o)`` of the run, JSON) and ``offset``, the length (m)
  of the base-frame shift (paper Sec. VI-C);
- ``metadata`` (JSON): ``condition`` (the experimental group, e.g. ``"fixed"``), ``info`` (the
  task's measurements, e.g. the peg's final ``depth`` in m), ``verdict`` (the task's reason for a
  failed task, or ``None``), ``offset`` (the shift vector (3,), m, base frame), ``n_basis`` of
  the DMP and ``source`` (:data:`SIMULATED`, or the real robot the episode ran on);
- ``arrays``: the :class:`~contact_skills.runtime.execution.EpisodeRecord` arrays
  ``t, p, q, wrench, K, p_c, q_c`` (one row per 1 ms cycle) as **float32**, to keep 1 kHz records
  small (a 13 s peg-in-hole episode is 13,000 x 32 values). float32 keeps 7 significant digits:
  0.06 um at a 0.5 m position, 1 us at 13 s, 1e-7 of a unit quaternion, far below the sensor noise
  (0.1 N) and the robot's repeatability (0.1 mm). :func:`load_record` returns float64.

Compact episodes
----------------
A reproduce stores thousands of episodes; at 1 kHz their records would be nearly all of the
database. A simulated trial is deterministic in ``(seed, trial)`` and its stiffness source, so
its full record can always be made again: by default (:func:`save`) a simulated episode
keeps only the cycles the report and a reader need, exactly as recorded (:func:`compact_cycles`):

- every :data:`DECIMATION`-th cycle, for K(t), F_ext - F_d and the paths;
- :data:`EVENT_WINDOW` cycles on each side of the first contact (the first cycle whose force
  exceeds :data:`CONTACT_FORCE`) and of any cycle the caller marks, and before the end (the
  termination, the libfranka error or the finish), at full rate;

with ``cycle``, the index of each kept row in the full record. The row also keeps
``n_cycles``, the SHA-256 of the full-rate float32 arrays (:func:`record_hash`) and, in
``regeneration``, the task parameters and trial options beyond its columns (task, DMP, seed,
trial, fixed stiffness or policy checkpoint, offset). :func:`regenerate_record` re-runs the trial
and verifies the hash. An episode from a real robot cannot be re-run and is stored at full
rate. Episodes stored before schema version 2 are full rate; a re-run of one is verified against
its own arrays.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.runtime.episode import SIMULATED, EpisodeSpec, TrialResult
from contact_skills.runtime.execution import EpisodeRecord, Outcome
from contact_skills.runtime.sim_rig import start_trial
from contact_skills.storage.store import (
    Store,
    StoredEpisode,
    blob_to_dmp_arrays,
    dmp_arrays_to_blob,
)

if TYPE_CHECKING:
    from contact_skills.dmp import ContactDMP

__all__ = ["CONTACT_FORCE", "DECIMATION", "EVENT_WINDOW", "RECORD_DTYPE", "SIMULATED",
           "RegenerationError", "atomic_write", "compact_cycles", "expected_hash", "load_dmp",
           "load_record", "new_file_mode", "record_hash", "record_with_reference",
           "regenerate_record", "save", "save_dmp", "stored_spec", "verify_rerun", "write_text"]


def new_file_mode() -> int:
    """The permissions a new file gets from ``open``: ``0o666`` less the process's umask.
    ``tempfile.mkstemp`` makes its files ``0o600`` (owner only), which a file renamed into place
    would keep; a report folder copied to a web server, or read by a colleague, needs the usual
    mode."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` to a temporary file beside ``path``, flush it, then rename it to ``path``
    (with :func:`new_file_mode`'s permissions, as a file written in place would have)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.close(fd)
    os.chmod(tmp, new_file_mode())
    try:
        write(Path(tmp))
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    atomic_write(path, lambda p: p.write_text(text))


def save_dmp(path: str | Path, dmp: ContactDMP) -> None:
    """Write ``dmp`` to ``path`` atomically, in the store's DMP format (module docstring)."""
    blob = dmp_arrays_to_blob(*dmp.to_arrays())
    atomic_write(path, lambda p: p.write_bytes(blob))


def load_dmp(path: str | Path) -> ContactDMP:
    """The DMP saved at ``path`` by :func:`save_dmp`."""
    from contact_skills.dmp import ContactDMP

    return ContactDMP.from_arrays(*blob_to_dmp_arrays(Path(path).read_bytes()))


RECORD_DTYPE = np.float32
"""dtype of stored episode arrays (module docstring)."""

DECIMATION = 50
"""A compact episode keeps every ``DECIMATION``-th cycle (20 Hz at 1 kHz): twice the policy's
default rate (10 Hz), so every stiffness request of a SAC episode shows in K(t), and far above
the bandwidth of the paths the report plots."""

EVENT_WINDOW = 100
"""Cycles (100 ms at 1 kHz) kept at full rate on each side of an event (first contact, each
marked cycle) and before the end: a contact transient and the run-up to a termination or a
libfranka error play out within it."""

CONTACT_FORCE = 1.0
"""|F| (N) of the delivered wrench above which the tool is in contact: ten times the Axia80's
per-axis noise standard deviation (:class:`~contact_skills.sim.ft_sensor.Axia80`), so noise
alone does not trip it, and far below the task forces (several N)."""


class RegenerationError(RuntimeError):
    """A stored episode cannot be re-run, or its re-run differs from what was stored."""


def save(store: Store, result: TrialResult, *, full_rate: bool | None = None,
         marks: Iterable[int] = ()) -> int:
    """Store one episode (one transaction) and return its id: everything it keeps of what ran
    comes from the result's :class:`~contact_skills.runtime.episode.EpisodeSpec`.

    The spec's ``dmp_id`` must name a DMP of ``store`` and, for a policy's episode, its
    ``policy_id`` the checkpoint; its source's initial stiffness becomes the ``stiffness``
    column (a threshold schedule's parameters go in the metadata too), its rig the
    ``source``. ``full_rate``: keep every cycle (``True``) or the compact form (``False``,
    module docstring); ``None``: compact when the episode can be regenerated (simulated).
    ``marks``: cycles to keep at full rate (with :data:`EVENT_WINDOW` on each side) in a compact
    episode, e.g. where a caller saw something worth a close look. An option that cannot be kept
    faithfully is a ``ValueError`` here, not when the episode is regenerated.
    """
    spec = result.spec
    if spec is None:
        raise ValueError("a result without its EpisodeSpec cannot be stored: run it through "
                         "run_trial_sets (or a rig), which attaches it")
    if spec.dmp_id is None:
        raise ValueError("the episode's DMP is not in the store: its spec has no dmp_id")
    description = spec.source.description()
    if description["kind"] == "policy" and spec.policy_id is None:
        raise ValueError("a policy's episode needs its checkpoint's store id (spec.policy_id)")
    off = np.asarray(spec.offset, dtype=float)
    regenerable = spec.rig == SIMULATED
    if full_rate is False and not regenerable:
        raise ValueError(f"an episode that ran on {spec.rig} cannot be stored compact: nothing "
                         "else can re-create the cycles it drops")
    compact = regenerable if full_rate is None else not full_rate
    metadata = {"condition": spec.condition, "info": result.info, "verdict": result.verdict,
                "offset": off.tolist(), "n_basis": int(store.dmp_info(spec.dmp_id)["n_basis"]),
                "source": spec.rig}
    if description["kind"] == "schedule":
        metadata["schedule"] = {k: v for k, v in description.items() if k != "kind"}
    if result.cpu_seconds is not None:  # what the trial cost, for a run that reuses it
        metadata["cpu_seconds"] = float(result.cpu_seconds)
    regeneration = _regeneration(spec) if regenerable else None
    arrays, digest, n_cycles = None, None, None
    if result.record is not None:
        arrays = {k: np.asarray(v).astype(RECORD_DTYPE) for k, v in result.record.arrays().items()}
        digest, n_cycles = record_hash(arrays), len(result.record)
        if compact:
            cycles = compact_cycles(result.record, marks)
            arrays = {"cycle": cycles.astype(np.uint32),
                      **{k: v[cycles] for k, v in arrays.items()}}
    stiffness = np.asarray(spec.source.initial(spec.task), dtype=float).reshape(6)
    return store.add_episode(
        dmp_id=spec.dmp_id, task=spec.task.name, trial=result.trial, outcome=result.outcome,
        success=result.success, seed=result.seed, policy_id=spec.policy_id,
        reason=result.reason or "", stiffness=[float(k) for k in stiffness],
        offset=float(np.linalg.norm(off)), metadata=metadata, arrays=arrays,
        full_rate=not (compact and arrays is not None), n_cycles=n_cycles, record_hash=digest,
        regeneration=regeneration)


def record_hash(arrays: Mapping[str, ArrayLike]) -> str:
    """SHA-256 (hex) of a record's arrays as stored at full rate (:data:`RECORD_DTYPE`, in
    :attr:`EpisodeRecord.ARRAYS` order, each with its name and shape), which a regenerated
    record must match bit for bit."""
    h = hashlib.sha256()
    for name in EpisodeRecord.ARRAYS:
        a = np.ascontiguousarray(arrays[name], dtype=RECORD_DTYPE)
        h.update(f"{name}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def compact_cycles(record: EpisodeRecord, marks: Iterable[int] = ()) -> NDArray[np.int64]:
    """The cycles a compact episode keeps, sorted: every :data:`DECIMATION`-th one, the last
    one, and :data:`EVENT_WINDOW` cycles on each side of the first contact (:data:`CONTACT_FORCE`)
    and of every marked cycle, and before the end (the termination, the error or the finish)."""
    n = len(record)
    force = np.linalg.norm(np.asarray(record.wrench)[:, :3], axis=1)
    touching = np.flatnonzero(force > CONTACT_FORCE)
    events = [int(c) for c in marks] + ([int(touching[0])] if touching.size else [])
    bad = [c for c in events if not 0 <= c < n]
    if bad:
        raise ValueError(f"marked cycles {bad} are outside the record's {n} cycles")
    keep = np.zeros(n, dtype=bool)
    keep[::DECIMATION] = True
    keep[max(0, n - 1 - EVENT_WINDOW):] = True
    for c in events:
        keep[max(0, c - EVENT_WINDOW):c + EVENT_WINDOW + 1] = True
    return np.flatnonzero(keep)


def load_record(store: Store, episode_id: int) -> EpisodeRecord:
    """The stored episode ``episode_id`` as an :class:`EpisodeRecord` (arrays as float64), in
    the form it is stored in: every cycle, or for a compact episode only the kept cycles, each
    with its true ``t`` (plots of K(t), forces and paths draw from them as they are).

    ``meta`` holds the episode's columns (``id``, ``dmp_id``, ``policy_id``, ``task``, ``trial``,
    ``seed``, ``success``, ``stiffness``), its metadata, ``full_rate``, ``n_cycles`` (of the full
    record) and ``cycles``, the index of each row in the full record. :func:`regenerate_record`
    gives the full record of a compact episode. A :class:`LookupError` if the episode does not
    exist or was stored without arrays.
    """
    ep = store.get_episode(episode_id)
    missing = [k for k in EpisodeRecord.ARRAYS if k not in ep.arrays]
    if missing:
        raise LookupError(f"episode {episode_id} has no stored {', '.join(missing)} arrays")
    arrays: dict[str, Any] = {k: ep.arrays[k].astype(np.float64) for k in EpisodeRecord.ARRAYS}
    n = len(arrays["t"])
    cycles = ep.arrays["cycle"].astype(np.int64) if "cycle" in ep.arrays else np.arange(n)
    return EpisodeRecord(**arrays, outcome=Outcome(ep.outcome), reason=ep.reason or None,
                         meta=_meta(ep, cycles))


def record_with_reference(store: Store, episode_id: int, full: bool = False,
                          references: dict[int, NDArray[np.float64]] | None = None
                          ) -> tuple[EpisodeRecord, NDArray[np.float64]]:
    """The episode's record (re-run at full rate with ``full`` if it is stored compact,
    :func:`regenerate_record`) and its DMP's wrench reference ``F_d`` at the record's cycles, as
    the figures and the exports show them. ``F_d`` depends on the phase only, so the DMP's own
    rollout at 1 ms gives it, whatever the trial's start or offset; ``references`` keeps each
    DMP's, by id, across calls."""
    record = load_record(store, episode_id)
    if full and not record.meta["full_rate"]:
        record = regenerate_record(store, episode_id)
    references = {} if references is None else references
    dmp_id = record.meta["dmp_id"]
    if dmp_id not in references:
        references[dmp_id] = store.get_dmp(dmp_id).rollout(dt=1e-3).wrenches
    F_d = references[dmp_id]
    cycles = np.minimum(np.asarray(record.meta["cycles"]), len(F_d) - 1)
    return record, F_d[cycles]


def regenerate_record(store: Store, episode_id: int) -> EpisodeRecord:
    """Re-run the simulated episode ``episode_id`` and return its full 1 kHz record, verified.

    Trials are deterministic in ``(seed, trial)`` and the stiffness source (fixed, the stored
    threshold schedule, or the checkpoint's policy), so the same task,
    DMP, source and trial options give the same record bit for bit; the re-run is the
    episode's spec (:func:`stored_spec`) run again on the simulation, like the original. Its
    :data:`RECORD_DTYPE` arrays must match the stored ``record_hash`` (an episode stored before
    the hash was kept: its own full-rate arrays, re-run with the default trial options), else
    :class:`RegenerationError`: the code, the DMP, the checkpoint or the settings changed since.
    The record holds the simulation's own float64 values; ``meta`` is :func:`load_record`'s,
    with ``verified`` (what the run was checked against).
    """
    from contact_skills.runtime.sim_rig import SimRig
    from contact_skills.runtime.trials import run_episode

    ep = store.get_episode(episode_id, with_arrays=False)
    expected, against = expected_hash(store, ep)
    r = run_episode(SimRig(), stored_spec(store, ep))
    verify_rerun(episode_id, r.record, expected, against)
    meta = {**_meta(ep, np.arange(len(r.record))), "full_rate": True, "verified": against}
    return replace(r.record, meta=meta)


def expected_hash(store: Store, ep: StoredEpisode) -> tuple[str, str]:
    """The hash a re-run of the stored episode ``ep`` must match, and what it is: the stored
    ``record_hash``, or for an episode stored before hashes were kept (hence at full rate) its
    own arrays'. :class:`RegenerationError` for a real robot's episode, which cannot be re-run."""
    source = ep.metadata.get("source", SIMULATED)
    if source != SIMULATED:
        raise RegenerationError(f"episode {ep.id} ran on {source}, not in simulation: its "
                                "stored record is the only one")
    if ep.record_hash is None:
        return record_hash(load_record(store, ep.id).arrays()), "the stored arrays"
    return ep.record_hash, "the stored hash"


def verify_rerun(episode_id: int, record: EpisodeRecord, expected: str, against: str,
                 consequence: str = "") -> None:
    """:class:`RegenerationError` unless the re-run ``record`` hashes to ``expected``
    (``against`` says what that is, ``consequence`` what the caller then does not do)."""
    got = record_hash(record.arrays())
    if got != expected:
        raise RegenerationError(
            f"episode {episode_id} re-ran differently: its record hashes to {got[:12]}..., "
            f"{against} to {expected[:12]}... (the code, the DMP, the policy or the trial "
            f"settings changed since it was stored){consequence}")


def stored_spec(store: Store, ep: StoredEpisode) -> EpisodeSpec:
    """The :class:`~contact_skills.runtime.episode.EpisodeSpec` the stored episode ``ep`` ran:
    its task and parameters, DMP, stiffness source (the checkpoint's policy, the stored
    threshold schedule or the fixed stiffness, by
    :func:`~contact_skills.runtime.stiffness.stiffness_source`), seed, trial, offset and trial
    options (the source's own, such as a policy's wrench low-pass, merged in as when it ran)."""
    from contact_skills.runtime.stiffness import stiffness_source
    from contact_skills.runtime.task import get_task
    from contact_skills.runtime.trials import TrialSet

    kept = ep.regeneration or {}
    task = get_task(ep.task, _decode(kept.get("task_params")))
    if ep.policy_id is not None:
        described = {"kind": "policy", "checkpoint": store.get_checkpoint(ep.policy_id)["path"]}
    elif "schedule" in ep.metadata:
        described = {"kind": "schedule", **ep.metadata["schedule"]}
    else:
        described = {"kind": "fixed", "K": ep.stiffness}
    options = {**(_decode(kept.get("options")) or {}), "offset": ep.metadata["offset"]}
    (spec,) = TrialSet(task, store.get_dmp(ep.dmp_id), stiffness_source(described), (ep.trial,),
                       ep.seed, options, dmp_id=ep.dmp_id, policy_id=ep.policy_id,
                       condition=ep.metadata.get("condition", "")).specs()
    return spec


def _meta(ep: StoredEpisode, cycles: NDArray[np.int64]) -> dict[str, Any]:
    """A record's ``meta`` for the stored episode ``ep`` whose rows are ``cycles``."""
    return {"id": ep.id, "dmp_id": ep.dmp_id, "policy_id": ep.policy_id, "task": ep.task,
            "trial": ep.trial, "seed": ep.seed, "success": ep.success,
            "stiffness": ep.stiffness, **ep.metadata, "full_rate": ep.full_rate,
            "n_cycles": len(cycles) if ep.n_cycles is None else ep.n_cycles, "cycles": cycles}


# --- regeneration settings ---------------------------------------------------------------------
#
# Trial options and task parameters are plain values, tuples (Axia80's noise) and frozen
# dataclasses of this package (TerminationRule, Axia80, a task's params). JSON has no tuples,
# dataclasses or infinities (TerminationRule disables an element with math.inf), so each is
# tagged; decoding imports dataclasses from contact_skills only.

_TRIAL_OPTIONS = frozenset(
    p.name for p in inspect.signature(start_trial).parameters.values()
    if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name not in ("seed", "trial"))
"""Keyword arguments a trial runs with (:func:`~contact_skills.runtime.start_trial`'s)."""


def _regeneration(spec: EpisodeSpec) -> dict[str, Any]:
    """The settings :func:`regenerate_record` needs beyond the episode's columns (the task's
    parameters and the trial options), checked to decode to exactly what ran."""
    unknown = set(spec.options) - _TRIAL_OPTIONS
    if unknown:
        raise ValueError(f"unknown trial options {', '.join(sorted(unknown))}; a trial takes "
                         f"{', '.join(sorted(_TRIAL_OPTIONS - {'offset'}))}")
    kept = {"options": dict(spec.options), "task_params": spec.task.params}
    encoded = {k: _encode(v, k) for k, v in kept.items()}
    if _decode(json.loads(json.dumps(encoded))) != kept:
        raise ValueError(f"the trial settings {kept!r} do not survive being stored")
    return encoded


RENAMED_MODULES = {
    "contact_skills.robot.ft_sensor": "contact_skills.sim.ft_sensor",
    "contact_skills.robot.physics": "contact_skills.sim.physics",
}
"""Where the modules of the dataclasses a trial's options can hold (the sensor model
:class:`~contact_skills.sim.ft_sensor.Axia80` and :class:`~contact_skills.sim.physics.Physics`;
a task's parameters and the termination rule did not move) lived before the package re-housing
(issue 27): a stored setting names its dataclass by module path, and decoding maps the old path
to the new one, so an older store regenerates its episodes unchanged (no table changes)."""


def _encode(value: Any, where: str) -> Any:
    """``value`` as JSON-able data that :func:`_decode` turns back into an equal value."""
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else {"__float__": repr(value)}
    if isinstance(value, list):
        return [_encode(v, where) for v in value]
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v, where) for v in value]}
    if isinstance(value, Mapping) and all(isinstance(k, str) and not k.startswith("__")
                                          for k in value):
        return {k: _encode(v, f"{where}.{k}") for k, v in value.items()}
    cls = type(value)
    if dataclasses.is_dataclass(value) and cls.__module__.startswith("contact_skills."):
        return {"__dataclass__": f"{cls.__module__}:{cls.__qualname__}",
                "fields": {f.name: _encode(getattr(value, f.name), f"{where}.{f.name}")
                           for f in dataclasses.fields(value) if f.init}}
    raise ValueError(f"trial setting {where} = {value!r} ({cls.__name__}) cannot be stored for "
                     "regeneration")


def _decode(value: Any) -> Any:
    """Inverse of :func:`_encode`."""
    if isinstance(value, list):
        return [_decode(v) for v in value]
    if not isinstance(value, dict):
        return value
    if "__float__" in value:
        return float(value["__float__"])
    if "__tuple__" in value:
        return tuple(_decode(v) for v in value["__tuple__"])
    if "__dataclass__" in value:
        module, name = value["__dataclass__"].split(":")
        module = RENAMED_MODULES.get(module, module)
        if not module.startswith("contact_skills."):
            raise RegenerationError(f"refusing to build {module}:{name} (not contact_skills')")
        cls = getattr(importlib.import_module(module), name)
        return cls(**{k: _decode(v) for k, v in value["fields"].items()})
    return {k: _decode(v) for k, v in value.items()}
