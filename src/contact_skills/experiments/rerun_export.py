"""A stored episode or demonstration as a rerun recording (``.rrd``), to look at in rerun's viewer.

:func:`write_episode` writes an episode's full-rate record (a compact simulated episode is first
re-run and hash-checked by :func:`~contact_skills.storage.persistence.regenerate_record`, as
``show --episode ID --full`` does; a real robot's episode is stored at full rate already), and
:func:`write_demonstration` a demonstration. Both index every row on two timelines: ``time``
(the record's time in seconds, a duration) and ``cycle`` (the row's 1 ms control cycle; a
demonstration's sample index). Whole arrays go through :func:`rerun.send_columns`, one call per
entity, so a 13 s episode's 13,000 rows cost no per-row call. The entities
(:data:`ENTITIES`):

- ``world/tcp/measured``, ``world/tcp/commanded``: the measured TCP pose ``(p, q)`` and the
  commanded one ``(p_c, q_c)`` as a :class:`rerun.Transform3D` per cycle (base frame, with
  axes drawn), and ``world/path/measured``, ``world/path/commanded`` their whole paths as one
  static :class:`rerun.LineStrips3D` each (beside, not under, the moving frames, which would
  carry them along);
- ``force/F_ext``, ``moment/M_ext``: the wrench at the sensor, as delivered (TCP frame), three
  scalars per cycle (``x, y, z``), and ``force/F_d``, ``moment/M_d``: the DMP's wrench reference
  at the same cycles;
- ``K_p/in_force``, ``K_o/in_force``: the stiffness the gain limiter applied in each cycle
  (``K^p``, ``K^o`` per axis);
- ``K_p/requested``, ``K_o/requested``: the stiffness at the source's own rate, one row per
  request (every ``source.period`` cycles from cycle 0, e.g. a policy's 100; a single one at
  cycle 0 for a fixed stiffness). The record does not keep the requests themselves, only the
  stiffness in force, so these rows are ``K`` in force at the request cycles: the request
  limited by the gain limiter's range and rate (which reaches a constant request within its
  rate limit), not the raw request;
- ``events``: the outcome as a :class:`rerun.TextLog` at the record's last cycle (``finished``,
  ``terminated (Fz)``, ``error (...)``, and success or failure by the task's judge).

A demonstration has ``world/tcp/measured``, ``world/path/measured``, ``force/F_ext`` and
``moment/M_ext`` (what the teacher's sensor read) and no reference, stiffness or outcome.

``rerun-sdk`` is the optional ``viz`` extra; without it :func:`import_rerun` raises
:class:`~contact_skills.core.extras.MissingExtra` naming it.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.extras import MissingExtra
from contact_skills.storage.persistence import atomic_write

if TYPE_CHECKING:
    from contact_skills.core.demonstration import Demonstration
    from contact_skills.runtime.execution import EpisodeRecord
    from contact_skills.storage.store import Store

__all__ = ["APPLICATION_ID", "ENTITIES", "INSTALL_HINT", "ExportResult", "import_rerun",
           "request_cycles", "write_demonstration", "write_episode"]

INSTALL_HINT = 'pip install -e ".[viz]"'
APPLICATION_ID = "contact-skills"

ENTITIES: dict[str, str] = {
    "world/tcp/measured": "measured TCP pose, one transform per cycle",
    "world/tcp/commanded": "commanded TCP pose X_c, one transform per cycle",
    "world/path/measured": "the measured TCP path (static)",
    "world/path/commanded": "the commanded TCP path (static)",
    "force/F_ext": "force at the sensor (TCP frame), x y z per cycle",
    "force/F_d": "the DMP's force reference, x y z per cycle",
    "moment/M_ext": "moment at the sensor (TCP frame), x y z per cycle",
    "moment/M_d": "the DMP's moment reference, x y z per cycle",
    "K_p/in_force": "translational stiffness applied, x y z per cycle",
    "K_o/in_force": "rotational stiffness applied, x y z per cycle",
    "K_p/requested": "translational stiffness at each request of the source",
    "K_o/requested": "rotational stiffness at each request of the source",
    "events": "the outcome at the last cycle",
}
"""Every entity an episode's recording holds, with what it is (module docstring)."""

_AXES = ["x", "y", "z"]
_MEASURED, _COMMANDED, _REFERENCE = (31, 119, 180), (255, 127, 14), (120, 120, 120)


@dataclass(frozen=True)
class ExportResult:
    """What :func:`write_episode` or :func:`write_demonstration` wrote."""

    path: str
    what: str
    rows: int
    requests: int | None
    duration: float
    bytes: int
    write_seconds: float
    entities: list[str]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def import_rerun():
    """``rerun``, or :class:`MissingExtra` naming the ``viz`` extra."""
    try:
        import rerun as rr
    except ImportError as e:
        raise MissingExtra(f"writing a rerun recording needs rerun-sdk, which is not installed "
                           f"({e}); install the extra: {INSTALL_HINT}") from None
    return rr


def request_cycles(store: Store, episode_id: int, n: int) -> NDArray[np.int64]:
    """The cycles (of a record of ``n``) at which the episode's stiffness source was asked for a
    stiffness: every ``source.period`` cycles from 0 (the source of the episode's stored spec),
    or only cycle 0 for a source without a period."""
    from contact_skills.storage.persistence import stored_spec

    period = stored_spec(store, store.get_episode(episode_id, with_arrays=False)).source.period
    return np.arange(0, n, int(period), dtype=np.int64) if period else np.zeros(1, np.int64)


def write_episode(path: str | Path, record: EpisodeRecord, F_d: ArrayLike,
                  requests: ArrayLike, *, name: str) -> ExportResult:
    """Write ``record`` (every cycle), its wrench reference ``F_d`` (n, 6) at the same rows and
    the stiffness at the request cycles ``requests`` to the rerun file ``path`` (atomically), as
    the recording ``name``; the entities are the module docstring's."""
    rr = import_rerun()
    start = time.perf_counter()
    n = len(record)
    F_d = np.asarray(F_d, float).reshape(n, 6)
    requests = np.asarray(requests, np.int64)
    if n == 0 or requests.size == 0 or requests.min() < 0 or requests.max() >= n:
        raise ValueError(f"{name}: {n} cycles and request cycles "
                         f"{requests.tolist()[:5]}...: nothing to export, or a request outside")
    t = np.asarray(record.t, float)

    def write(tmp: Path) -> None:
        rec = _recording(rr, tmp, name)
        index = _index(rr, t, np.arange(n))
        _poses(rr, rec, index, "measured", record.p, record.q, _MEASURED)
        _poses(rr, rec, index, "commanded", record.p_c, record.q_c, _COMMANDED)
        w = np.asarray(record.wrench, float)
        for entity, values, colour in (("force/F_ext", w[:, :3], _MEASURED),
                                       ("force/F_d", F_d[:, :3], _REFERENCE),
                                       ("moment/M_ext", w[:, 3:], _MEASURED),
                                       ("moment/M_d", F_d[:, 3:], _REFERENCE)):
            _series(rr, rec, entity, index, values, colour)
        K = np.asarray(record.K, float)
        at = _index(rr, t[requests], requests)
        for part, cols in (("K_p", slice(0, 3)), ("K_o", slice(3, 6))):
            _series(rr, rec, f"{part}/in_force", index, K[:, cols], _MEASURED)
            _series(rr, rec, f"{part}/requested", at, K[requests, cols], _COMMANDED,
                    points=True)
        text, level = _outcome(record)
        rec.send_columns("events", _index(rr, t[-1:], [n - 1]),
                         rr.TextLog.columns(text=[text], level=[level]))
        rec.flush()
        rec.disconnect()

    atomic_write(path, write)
    return ExportResult(str(path), name, n, int(requests.size), float(t[-1] - t[0]),
                        Path(path).stat().st_size, time.perf_counter() - start, list(ENTITIES))


def write_demonstration(path: str | Path, demo: Demonstration, *, name: str) -> ExportResult:
    """Write demonstration ``demo`` (its pose, path and wrench per sample, the ``cycle``
    timeline its sample index) to the rerun file ``path`` (atomically) as the recording
    ``name``."""
    rr = import_rerun()
    start = time.perf_counter()
    n = len(demo.t)
    if n == 0:
        raise ValueError(f"{name} has no samples: nothing to export")
    t = np.asarray(demo.t, float)
    entities = ["world/tcp/measured", "world/path/measured", "force/F_ext", "moment/M_ext"]

    def write(tmp: Path) -> None:
        rec = _recording(rr, tmp, name)
        index = _index(rr, t, np.arange(n))
        _poses(rr, rec, index, "measured", demo.positions, demo.quaternions, _MEASURED)
        _series(rr, rec, "force/F_ext", index, demo.wrenches[:, :3], _MEASURED)
        _series(rr, rec, "moment/M_ext", index, demo.wrenches[:, 3:], _MEASURED)
        rec.flush()
        rec.disconnect()

    atomic_write(path, write)
    return ExportResult(str(path), name, n, None, float(t[-1] - t[0]), Path(path).stat().st_size,
                        time.perf_counter() - start, entities)


def _recording(rr, path: Path, name: str):
    """A recording stream of its own (not rerun's global one) saving to ``path``."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=name.replace(" ", "-"))
    rec.save(path)
    rec.send_recording_name(name)
    return rec


def _index(rr, t: ArrayLike, cycles: ArrayLike) -> list:
    """The ``time`` (seconds) and ``cycle`` timelines of some rows."""
    return [rr.TimeColumn("time", duration=np.asarray(t, float)),
            rr.TimeColumn("cycle", sequence=np.asarray(cycles, np.int64))]


def _poses(rr, rec, index, which: str, p: ArrayLike, q: ArrayLike, colour) -> None:
    """A TCP's pose per row (``world/tcp/which``, scalar-first ``q`` turned to rerun's
    scalar-last) and its path (``world/path/which``)."""
    p = np.asarray(p, float)
    xyzw = np.asarray(q, float)[:, [1, 2, 3, 0]]
    rec.log(f"world/tcp/{which}", rr.TransformAxes3D(0.05), static=True)
    rec.send_columns(f"world/tcp/{which}", index,
                     rr.Transform3D.columns(translation=p, quaternion=xyzw))
    rec.log(f"world/path/{which}", rr.LineStrips3D([p], colors=[colour], radii=[0.0005]),
            static=True)


def _series(rr, rec, entity: str, index, values: ArrayLike, colour, points: bool = False):
    """Three scalars per row (``x, y, z``) on ``entity``, drawn as lines (or as points)."""
    values = np.ascontiguousarray(values, float)
    shades = [tuple(int(c * f) for c in colour) for f in (1.0, 0.7, 0.4)]
    style = (rr.SeriesPoints(names=_AXES, colors=shades, marker_sizes=[3.0] * 3) if points
             else rr.SeriesLines(names=_AXES, colors=shades))
    rec.log(entity, style, static=True)
    rec.send_columns(entity, index, rr.Scalars.columns(scalars=values))


def _outcome(record: EpisodeRecord) -> tuple[str, str]:
    """The outcome's line and its log level: ``"terminated (Fz) at 4.060 s: failure"``."""
    outcome = getattr(record.outcome, "value", str(record.outcome))
    why = f" ({record.reason})" if record.reason else ""
    success = record.meta.get("success")
    verdict = "" if success is None else (": success" if success else ": failure")
    level = "ERROR" if outcome == "error" else ("INFO" if success else "WARN")
    return f"{outcome}{why} at {float(record.t[-1]):.3f} s{verdict}", level
