"""SQLite store for demonstrations, DMPs, episodes and training runs (stdlib :mod:`sqlite3`).

The paper keeps its data in SQLite so that C++ and Python tools share it; here too every sample is
a plain row, readable without this package::

    SELECT t, x, y, z, fx FROM demo_samples WHERE demo_id = 1 ORDER BY idx;

Schema (version :data:`SCHEMA_VERSION`; JSON columns hold UTF-8 JSON text, ``*blob`` columns the
bytes of ``numpy.savez_compressed`` (episode arrays since version 2: :func:`series_to_blob`),
``created``/``updated`` ISO 8601 UTC text):

- ``schema_version(version, applied)``: one row per applied migration.
- ``demonstrations(id, task, source, sample_rate, n_samples, duration, notes, meta JSON, created)``
- ``demo_samples(demo_id -> demonstrations, idx, t, x, y, z, qw, qx, qy, qz, fx, fy, fz, mx, my,
  mz)``, primary key ``(demo_id, idx)``; units and frames as in :mod:`contact_skills.core.spatial`.
- ``dmps(id, demo_id -> demonstrations, n_basis, params JSON, weights blob, created)``: the DMP's
  own serialisation, ``ContactDMP.to_arrays()`` -> ``(params, arrays)``.
- ``training_runs(id, task, dmp_id -> dmps, config JSON, status, steps, created, updated,
  cpu_seconds)``: ``cpu_seconds`` is what the run's training has cost, learner and environment
  processes, summed over its sessions (NULL for runs trained before version 3).
- ``checkpoints(id, run_id -> training_runs, step, path, created)``: a saved policy.
- ``episodes(id, dmp_id -> dmps, policy_id -> checkpoints or NULL for a fixed stiffness, task,
  trial, seed, outcome in finished|terminated|error, reason, success 0|1, stiffness JSON, offset,
  metadata JSON, arrays blob, created, full_rate 0|1, n_cycles, record_hash, regeneration JSON)``;
  ``full_rate = 0`` marks a compact episode (``arrays`` holds some cycles, named by its ``cycle``
  array), which then has the SHA-256 ``record_hash`` of its full-rate arrays and the
  ``regeneration`` settings to re-run it (:mod:`contact_skills.storage.persistence`). Episodes
  stored before version 2 are full rate, with ``n_cycles``, ``record_hash`` and ``regeneration``
  NULL.
- ``learning_curve(run_id -> training_runs, step, episode, ret, success, length)``

The connection runs in WAL mode with foreign keys on. Every write is one transaction: an
interrupted write leaves nothing behind. Migrations (:data:`MIGRATIONS`) are applied in order on
open, each in its own transaction, and recorded in ``schema_version``; reopening is a no-op.
"""

from __future__ import annotations

import io
import itertools
import json
import lzma
import sqlite3
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol, Self

import numpy as np

from contact_skills.core.demonstration import Demonstration

__all__ = [
    "DEFAULT_DB",
    "MIGRATIONS",
    "OUTCOMES",
    "SCHEMA_VERSION",
    "NotFoundError",
    "Store",
    "StoreError",
    "StoredEpisode",
    "arrays_to_blob",
    "blob_to_arrays",
    "blob_to_dmp_arrays",
    "dmp_arrays_to_blob",
    "series_to_blob",
]

DEFAULT_DB = Path("contact-skills.db")
"""Default database file, in the working directory."""

OUTCOMES = ("finished", "terminated", "error")
"""Episode outcomes: ran to the end, stopped by a termination rule, or stopped by a robot error."""

_savepoints = itertools.count()

SAMPLE_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "fx", "fy", "fz", "mx", "my", "mz")


class StoreError(RuntimeError):
    """A store operation failed; the message is one line."""


class NotFoundError(StoreError, LookupError):
    """No record with the requested id."""


class SerialisableDMP(Protocol):
    """What the store needs from a DMP (``contact_skills.dmp.ContactDMP`` provides it)."""

    n_basis: int

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]: ...


# --- schema ------------------------------------------------------------------------------------

_V1 = (
    """CREATE TABLE demonstrations (
        id INTEGER PRIMARY KEY,
        task TEXT NOT NULL,
        source TEXT NOT NULL,
        sample_rate REAL NOT NULL CHECK (sample_rate > 0),
        n_samples INTEGER NOT NULL,
        duration REAL NOT NULL,
        notes TEXT NOT NULL DEFAULT '',
        meta TEXT NOT NULL DEFAULT '{}',
        created TEXT NOT NULL)""",
    """CREATE TABLE demo_samples (
        demo_id INTEGER NOT NULL REFERENCES demonstrations(id) ON DELETE CASCADE,
        idx INTEGER NOT NULL,
        t REAL NOT NULL,
        x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
        qw REAL NOT NULL, qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL,
        fx REAL NOT NULL, fy REAL NOT NULL, fz REAL NOT NULL,
        mx REAL NOT NULL, my REAL NOT NULL, mz REAL NOT NULL,
        PRIMARY KEY (demo_id, idx)) WITHOUT ROWID""",
    """CREATE TABLE dmps (
        id INTEGER PRIMARY KEY,
        demo_id INTEGER NOT NULL REFERENCES demonstrations(id),
        n_basis INTEGER NOT NULL CHECK (n_basis > 0),
        params TEXT NOT NULL,
        weights BLOB NOT NULL,
        created TEXT NOT NULL)""",
    "CREATE INDEX dmps_demo ON dmps(demo_id)",
    """CREATE TABLE training_runs (
        id INTEGER PRIMARY KEY,
        task TEXT NOT NULL,
        dmp_id INTEGER REFERENCES dmps(id),
        config TEXT NOT NULL DEFAULT '{}',
        status TEXT NOT NULL,
        steps INTEGER NOT NULL DEFAULT 0,
        created TEXT NOT NULL,
        updated TEXT NOT NULL)""",
    """CREATE TABLE checkpoints (
        id INTEGER PRIMARY KEY,
        run_id INTEGER NOT NULL REFERENCES training_runs(id),
        step INTEGER NOT NULL,
        path TEXT NOT NULL,
        created TEXT NOT NULL)""",
    "CREATE INDEX checkpoints_run ON checkpoints(run_id, step)",
    """CREATE TABLE episodes (
        id INTEGER PRIMARY KEY,
        dmp_id INTEGER NOT NULL REFERENCES dmps(id),
        policy_id INTEGER REFERENCES checkpoints(id),
        task TEXT NOT NULL,
        trial INTEGER NOT NULL,
        seed INTEGER,
        outcome TEXT NOT NULL CHECK (outcome IN ('finished', 'terminated', 'error')),
        reason TEXT NOT NULL DEFAULT '',
        success INTEGER NOT NULL CHECK (success IN (0, 1)),
        stiffness TEXT,
        offset REAL NOT NULL DEFAULT 0,
        metadata TEXT NOT NULL DEFAULT '{}',
        arrays BLOB,
        created TEXT NOT NULL)""",
    "CREATE INDEX episodes_dmp ON episodes(dmp_id, policy_id)",
    """CREATE TABLE learning_curve (
        run_id INTEGER NOT NULL REFERENCES training_runs(id),
        step INTEGER NOT NULL,
        episode INTEGER NOT NULL,
        ret REAL NOT NULL,
        success INTEGER NOT NULL CHECK (success IN (0, 1)),
        length INTEGER NOT NULL)""",
    "CREATE INDEX learning_curve_run ON learning_curve(run_id, step)",
)


def _sql(*statements: str) -> Callable[[sqlite3.Connection], None]:
    def migrate(conn: sqlite3.Connection) -> None:
        for s in statements:
            conn.execute(s)

    return migrate


_V2 = (
    # existing episodes were stored whole: full rate, and their own arrays verify a re-run
    ("ALTER TABLE episodes ADD COLUMN full_rate INTEGER NOT NULL DEFAULT 1 "
     "CHECK (full_rate IN (0, 1))"),
    "ALTER TABLE episodes ADD COLUMN n_cycles INTEGER",
    "ALTER TABLE episodes ADD COLUMN record_hash TEXT",
    "ALTER TABLE episodes ADD COLUMN regeneration TEXT",
)

_V3 = (
    # a run trained before was not measured: NULL, not 0
    "ALTER TABLE training_runs ADD COLUMN cpu_seconds REAL",
)

MIGRATIONS: list[Callable[[sqlite3.Connection], None]] = [_sql(*_V1), _sql(*_V2), _sql(*_V3)]
"""``MIGRATIONS[v - 1]`` brings the schema from version ``v - 1`` to ``v``. Append, never edit."""

SCHEMA_VERSION = len(MIGRATIONS)


# --- helpers -----------------------------------------------------------------------------------


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _json(value: Any, what: str) -> str:
    try:
        return json.dumps(value, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as e:
        raise StoreError(f"{what} is not JSON-serialisable ({e})") from None


def arrays_to_blob(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Bytes of ``numpy.savez_compressed`` of named arrays (lossless)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return buf.getvalue()


def blob_to_arrays(blob: bytes) -> dict[str, np.ndarray]:
    """Inverse of :func:`arrays_to_blob` and of :func:`series_to_blob` (no pickles)."""
    if blob.startswith(_SERIES_MAGIC):
        return _blob_to_series(blob)
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


_SERIES_MAGIC = b"CSSERIES1\n"
"""First bytes of a :func:`series_to_blob` blob (a savez blob begins with a zip header)."""


def series_to_blob(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Time series (arrays sharing their first axis, one row per sample) in fewer bytes than
    :func:`arrays_to_blob`, losslessly.

    A sensor-rate record is dominated by the low mantissa bits of noisy signals, which no
    general compressor finds patterns in; its high bytes (sign, exponent, leading mantissa) change
    slowly. So each column's bit patterns are differenced along time (as unsigned integers,
    wrapping: exact for any value, NaN included), the bytes are regrouped by significance
    (all first bytes, then all second bytes, ...) so the slowly changing ones sit together, and
    the whole is LZMA-compressed. The layout (names, dtypes, shapes) is a JSON header.
    """
    header, planes = [], []
    for name, value in arrays.items():
        a = np.asarray(value)
        if a.ndim == 0 or a.dtype.kind not in "biuf":
            raise StoreError(f"series {name!r} must be a numeric array with a time axis, "
                             f"got {a.dtype} of shape {a.shape}")
        header.append([name, a.dtype.str, list(a.shape)])
        cols = int(np.prod(a.shape[1:], dtype=int))
        bits = np.ascontiguousarray(a).reshape(a.shape[0], cols).view(f"u{a.dtype.itemsize}").T
        delta = np.diff(bits, axis=1, prepend=np.zeros((bits.shape[0], 1), bits.dtype))
        planes.append(np.ascontiguousarray(delta).view(np.uint8)
                      .reshape(*delta.shape, a.dtype.itemsize).transpose(2, 0, 1).tobytes())
    head = _json(header, "series layout").encode()
    return (_SERIES_MAGIC + len(head).to_bytes(4, "little") + head
            + lzma.compress(b"".join(planes), preset=9 | lzma.PRESET_EXTREME))


def _blob_to_series(blob: bytes) -> dict[str, np.ndarray]:
    """Inverse of :func:`series_to_blob`."""
    at = len(_SERIES_MAGIC)
    size = int.from_bytes(blob[at:at + 4], "little")
    header = json.loads(blob[at + 4:at + 4 + size])
    payload, out = lzma.decompress(blob[at + 4 + size:]), {}
    for name, dtype, shape in header:
        dt = np.dtype(dtype)
        n, cols = shape[0], int(np.prod(shape[1:], dtype=int))
        size = n * cols * dt.itemsize
        planes = np.frombuffer(payload[:size], np.uint8).reshape(dt.itemsize, cols, n)
        payload = payload[size:]
        delta = np.ascontiguousarray(planes.transpose(1, 2, 0)).view(f"u{dt.itemsize}")
        bits = np.cumsum(delta.reshape(cols, n), axis=1, dtype=delta.dtype)
        out[name] = np.ascontiguousarray(bits.T).view(dt).reshape(shape)
    return out


_DMP_PARAMS = "params"
"""Name of the JSON parameters inside a DMP blob."""


def dmp_arrays_to_blob(params: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> bytes:
    """The one serialised form of a DMP (``ContactDMP.to_arrays()``): its weight arrays and its
    parameters as JSON text in one :func:`arrays_to_blob`. The store's ``dmps.weights`` column
    and DMP files (:func:`contact_skills.storage.persistence.save_dmp`) hold exactly these bytes."""
    if _DMP_PARAMS in arrays:
        raise StoreError(f"a DMP array may not be called {_DMP_PARAMS!r}")
    return arrays_to_blob({**arrays, _DMP_PARAMS: np.array(_json(dict(params), "DMP params"))})


def blob_to_dmp_arrays(blob: bytes, params: Mapping[str, Any] | None = None
                       ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Inverse of :func:`dmp_arrays_to_blob`: ``(params, arrays)``. A blob written before the
    parameters were kept inside it takes them from ``params`` (the row's ``params`` column)."""
    arrays = blob_to_arrays(blob)
    inner = arrays.pop(_DMP_PARAMS, None)
    if inner is not None:
        return json.loads(str(inner)), arrays
    if params is None:
        raise StoreError("this DMP blob carries no parameters and none were given")
    return dict(params), arrays


@dataclass
class StoredEpisode:
    """One stored episode; ``arrays`` holds its time series (names chosen by the writer).

    ``full_rate`` is false for a compact episode, whose ``arrays`` hold some of its ``n_cycles``
    cycles; ``record_hash`` and ``regeneration`` are what the writer keeps to re-run and verify
    it (``None`` for episodes stored before schema version 2).
    """

    id: int
    dmp_id: int
    policy_id: int | None
    task: str
    trial: int
    seed: int | None
    outcome: str
    reason: str
    success: bool
    stiffness: Any
    offset: float
    metadata: dict[str, Any]
    created: str
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    full_rate: bool = True
    n_cycles: int | None = None
    record_hash: str | None = None
    regeneration: Any = None


# --- the store ---------------------------------------------------------------------------------


class Store:
    """A contact-skills database. ``Store(path)`` opens (and by default creates) it and migrates
    it to :data:`SCHEMA_VERSION`; use it as a context manager or call :meth:`close`.

    ``create=False`` refuses to create a missing file (for read-only commands).
    """

    def __init__(self, path: str | Path = DEFAULT_DB, *, create: bool = True) -> None:
        self.path = Path(path)
        if not create and not self.path.exists():
            raise StoreError(f"no database at {self.path}")
        try:
            # isolation_level=None: no implicit transactions; transaction() opens them explicitly
            self._conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            self._conn.row_factory = sqlite3.Row
            self._conn.execute("PRAGMA foreign_keys = ON")
            self._conn.execute("PRAGMA journal_mode = WAL")
            self._conn.execute("PRAGMA synchronous = NORMAL")
            self._migrate()
        except BaseException as e:
            if hasattr(self, "_conn"):
                self._conn.close()
            if isinstance(e, sqlite3.Error):
                raise StoreError(f"cannot open database {self.path}: {e}") from None
            raise

    # lifecycle

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connection(self) -> sqlite3.Connection:
        """The underlying connection, for plain SQL reads."""
        return self._conn

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """Group several writes into one transaction: all of them are kept, or none.

        Nestable (inner levels are savepoints); every ``add_*`` method uses it.
        """
        c = self._conn
        nested = c.in_transaction
        name = f"sp{next(_savepoints)}"
        c.execute(f"SAVEPOINT {name}" if nested else "BEGIN IMMEDIATE")
        try:
            yield c
        except BaseException as e:
            c.execute(f"ROLLBACK TO {name}" if nested else "ROLLBACK")
            if nested:
                c.execute(f"RELEASE {name}")
            if isinstance(e, sqlite3.IntegrityError):  # e.g. an unknown id in a foreign key
                raise StoreError(f"rejected by the database: {e}") from None
            raise
        c.execute(f"RELEASE {name}" if nested else "COMMIT")


    def _migrate(self) -> None:
        with self.transaction() as c:
            c.execute("CREATE TABLE IF NOT EXISTS schema_version ("
                      "version INTEGER PRIMARY KEY, applied TEXT NOT NULL)")
        while True:
            with self.transaction() as c:  # re-read inside: another process may have migrated
                version = self.schema_version
                if version > SCHEMA_VERSION:
                    raise StoreError(
                        f"database {self.path} has schema version {version}, newer than this "
                        f"contact-skills supports ({SCHEMA_VERSION}); upgrade contact-skills"
                    )
                if version == SCHEMA_VERSION:
                    return
                MIGRATIONS[version](c)
                c.execute("INSERT INTO schema_version (version, applied) VALUES (?, ?)",
                          (version + 1, _now()))

    @property
    def schema_version(self) -> int:
        """Highest applied migration (0 for an empty database)."""
        row = self._conn.execute("SELECT MAX(version) FROM schema_version").fetchone()
        return int(row[0] or 0)

    def counts(self) -> dict[str, int]:
        """Number of rows in each table."""
        tables = [r[0] for r in self._conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")]
        return {t: int(self._conn.execute(f'SELECT COUNT(*) FROM "{t}"').fetchone()[0])
                for t in tables}

    def _one(self, sql: str, args: Sequence[Any], what: str) -> sqlite3.Row:
        row = self._conn.execute(sql, args).fetchone()
        if row is None:
            raise NotFoundError(f"no {what} with id {args[0]}")
        return row

    # demonstrations

    def add_demonstration(self, demo: Demonstration) -> int:
        """Store a demonstration and its samples in one transaction; return its id."""
        meta = _json(demo.meta, "demonstration meta")
        data = np.hstack([demo.t[:, None], demo.positions, demo.quaternions, demo.wrenches])
        cols = ", ".join(SAMPLE_COLUMNS)
        with self.transaction() as c:
            cur = c.execute(
                "INSERT INTO demonstrations (task, source, sample_rate, n_samples, duration, "
                "notes, meta, created) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (demo.task, demo.source, demo.sample_rate, len(demo), demo.duration, demo.notes,
                 meta, _now()),
            )
            demo_id = int(cur.lastrowid)
            c.executemany(
                f"INSERT INTO demo_samples (demo_id, idx, {cols}) "
                f"VALUES (?, ?, {', '.join('?' * len(SAMPLE_COLUMNS))})",
                _sample_rows(demo_id, data),
            )
        return demo_id

    def get_demonstration(self, demo_id: int) -> Demonstration:
        """The stored demonstration, bit-identical to the one added."""
        row = self._one("SELECT * FROM demonstrations WHERE id = ?", (demo_id,), "demonstration")
        data = np.array(
            self._conn.execute(
                f"SELECT {', '.join(SAMPLE_COLUMNS)} FROM demo_samples WHERE demo_id = ? "
                "ORDER BY idx", (demo_id,)).fetchall(),
            dtype=float,
        ).reshape(-1, len(SAMPLE_COLUMNS))
        return Demonstration(
            data[:, 0], data[:, 1:4], data[:, 4:8], data[:, 8:14], task=row["task"],
            source=row["source"], sample_rate=row["sample_rate"], notes=row["notes"],
            meta=json.loads(row["meta"]),
        )

    def list_demonstrations(self) -> list[dict[str, Any]]:
        """Metadata of every demonstration (no samples), by id."""
        rows = self._conn.execute(
            "SELECT d.id, d.task, d.source, d.sample_rate, d.n_samples, d.duration, d.notes, "
            "d.created, (SELECT COUNT(*) FROM dmps WHERE demo_id = d.id) AS n_dmps "
            "FROM demonstrations d ORDER BY d.id")
        return [dict(r) for r in rows]

    # DMPs

    def add_dmp(self, dmp: SerialisableDMP, demo_id: int) -> int:
        """Store a fitted DMP (``dmp.to_arrays()``) against its demonstration; return its id."""
        params, arrays = dmp.to_arrays()
        params_json = _json(params, "DMP params")
        blob = dmp_arrays_to_blob(params, arrays)
        with self.transaction() as c:
            self._one("SELECT id FROM demonstrations WHERE id = ?", (demo_id,), "demonstration")
            cur = c.execute(
                "INSERT INTO dmps (demo_id, n_basis, params, weights, created) "
                "VALUES (?, ?, ?, ?, ?)", (demo_id, int(dmp.n_basis), params_json, blob, _now()))
            return int(cur.lastrowid)

    def get_dmp_arrays(self, dmp_id: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The stored ``(params, arrays)`` of a DMP, as ``to_arrays()`` returned them."""
        row = self._one("SELECT params, weights FROM dmps WHERE id = ?", (dmp_id,), "DMP")
        return blob_to_dmp_arrays(row["weights"], json.loads(row["params"]))

    def get_dmp(self, dmp_id: int):  # -> ContactDMP (imported lazily)
        """The stored DMP, rebuilt with ``ContactDMP.from_arrays``."""
        from contact_skills.dmp import ContactDMP

        return ContactDMP.from_arrays(*self.get_dmp_arrays(dmp_id))

    def dmp_info(self, dmp_id: int) -> dict[str, Any]:
        """Metadata of one DMP: id, demo_id, task, n_basis, params, created (no weights)."""
        row = self._one(
            "SELECT m.id, m.demo_id, d.task, m.n_basis, m.params, m.created, "
            "LENGTH(m.weights) AS weights_bytes FROM dmps m "
            "JOIN demonstrations d ON d.id = m.demo_id WHERE m.id = ?", (dmp_id,), "DMP")
        info = dict(row)
        info["params"] = json.loads(info["params"])
        return info

    def find_demonstration(self, task: str, source: str, **meta: Any) -> int | None:
        """Id of the first demonstration of ``task`` from ``source`` whose ``meta`` has every
        given item (e.g. ``seed=0`` for a simulated teacher's), or ``None``."""
        rows = self._conn.execute(
            "SELECT id, meta FROM demonstrations WHERE task = ? AND source = ? ORDER BY id",
            (task, source)).fetchall()
        for r in rows:
            m = json.loads(r["meta"])
            if all(m.get(k) == v for k, v in meta.items()):
                return int(r["id"])
        return None

    def find_dmp(self, demo_id: int, n_basis: int, alpha_z: float = 1.0) -> int | None:
        """Id of the first DMP of ``demo_id`` with ``n_basis`` basis functions and phase decay
        ``alpha_z`` (the fit's default, the paper's 1), or ``None``."""
        row = self._conn.execute(
            "SELECT id FROM dmps WHERE demo_id = ? AND n_basis = ? "
            "AND ABS(json_extract(params, '$.alpha_z') - ?) < 1e-12 ORDER BY id LIMIT 1",
            (demo_id, int(n_basis), float(alpha_z))).fetchone()
        return None if row is None else int(row["id"])

    def list_dmps(self) -> list[dict[str, Any]]:
        """Metadata of every DMP (no weights), by id."""
        rows = self._conn.execute(
            "SELECT m.id, m.demo_id, d.task, m.n_basis, LENGTH(m.weights) AS weights_bytes, "
            "m.created FROM dmps m JOIN demonstrations d ON d.id = m.demo_id ORDER BY m.id")
        return [dict(r) for r in rows]

    # episodes

    def add_episode(
        self,
        *,
        dmp_id: int,
        task: str,
        trial: int,
        outcome: str,
        success: bool,
        seed: int | None = None,
        policy_id: int | None = None,
        reason: str = "",
        stiffness: Any = None,
        offset: float = 0.0,
        metadata: Mapping[str, Any] | None = None,
        arrays: Mapping[str, np.ndarray] | None = None,
        full_rate: bool = True,
        n_cycles: int | None = None,
        record_hash: str | None = None,
        regeneration: Any = None,
    ) -> int:
        """Store one episode; ``policy_id`` is a checkpoint id, ``None`` for a fixed stiffness
        (then ``stiffness`` says which, e.g. ``[Kp, Ko]``). Returns its id.

        ``arrays`` are time series (:func:`series_to_blob`). A compact episode
        (``full_rate=False``) keeps only some cycles, so it must carry ``record_hash`` and
        ``regeneration`` (JSON): without them the dropped cycles would be lost for good.
        """
        if outcome not in OUTCOMES:
            raise StoreError(f"outcome must be one of {', '.join(OUTCOMES)}, got {outcome!r}")
        if not full_rate and (record_hash is None or regeneration is None):
            raise StoreError("a compact episode needs the record_hash and the regeneration "
                             "settings of its full-rate record")
        row = (
            dmp_id, policy_id, task, int(trial), None if seed is None else int(seed), outcome,
            reason, int(bool(success)),
            None if stiffness is None else _json(stiffness, "stiffness"),
            float(offset), _json(dict(metadata or {}), "episode metadata"),
            None if arrays is None else series_to_blob(arrays), _now(), int(bool(full_rate)),
            None if n_cycles is None else int(n_cycles), record_hash,
            None if regeneration is None else _json(regeneration, "regeneration settings"),
        )
        with self.transaction() as c:
            cur = c.execute(
                "INSERT INTO episodes (dmp_id, policy_id, task, trial, seed, outcome, reason, "
                "success, stiffness, offset, metadata, arrays, created, full_rate, n_cycles, "
                "record_hash, regeneration) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", row)
            return int(cur.lastrowid)

    def get_episode(self, episode_id: int, *, with_arrays: bool = True) -> StoredEpisode:
        """One stored episode (``with_arrays=False`` skips decoding the time series)."""
        r = self._one("SELECT * FROM episodes WHERE id = ?", (episode_id,), "episode")
        return StoredEpisode(
            id=r["id"], dmp_id=r["dmp_id"], policy_id=r["policy_id"], task=r["task"],
            trial=r["trial"], seed=r["seed"], outcome=r["outcome"], reason=r["reason"],
            success=bool(r["success"]),
            stiffness=None if r["stiffness"] is None else json.loads(r["stiffness"]),
            offset=r["offset"], metadata=json.loads(r["metadata"]), created=r["created"],
            arrays=blob_to_arrays(r["arrays"]) if with_arrays and r["arrays"] else {},
            full_rate=bool(r["full_rate"]), n_cycles=r["n_cycles"], record_hash=r["record_hash"],
            regeneration=None if r["regeneration"] is None else json.loads(r["regeneration"]),
        )

    def episode_bytes(self, episode_id: int) -> int:
        """Bytes the episode's values take in the database (its blob and text columns), the
        measure of what a stored episode costs."""
        row = self._one(
            "SELECT LENGTH(arrays), LENGTH(metadata), LENGTH(stiffness), LENGTH(regeneration), "
            "LENGTH(record_hash), LENGTH(reason), LENGTH(task), LENGTH(created) "
            "FROM episodes WHERE id = ?", (episode_id,), "episode")
        return sum(int(v or 0) for v in row)

    def list_episodes(self, **where: Any) -> list[dict[str, Any]]:
        """Episode metadata (no arrays), optionally filtered by equality on columns, e.g.
        ``list_episodes(dmp_id=3, policy_id=None)``."""
        allowed = {"dmp_id", "policy_id", "task", "trial", "seed", "outcome", "success"}
        unknown = set(where) - allowed
        if unknown:
            raise StoreError(f"cannot filter episodes by {', '.join(sorted(unknown))}")
        clauses = [f"{k} IS ?" for k in where]
        sql = ("SELECT id, dmp_id, policy_id, task, trial, seed, outcome, reason, success, "
               "stiffness, offset, metadata, created, full_rate, n_cycles FROM episodes")
        if clauses:
            sql += " WHERE " + " AND ".join(clauses)
        rows = [dict(r) for r in self._conn.execute(sql + " ORDER BY id", list(where.values()))]
        for r in rows:
            r["success"], r["full_rate"] = bool(r["success"]), bool(r["full_rate"])
            r["stiffness"] = None if r["stiffness"] is None else json.loads(r["stiffness"])
            r["metadata"] = json.loads(r["metadata"])
        return rows

    # training runs, checkpoints, learning curves

    def add_training_run(
        self, *, task: str, dmp_id: int | None, config: Mapping[str, Any],
        status: str = "running",
    ) -> int:
        """Start a training run record; returns its id."""
        now = _now()
        with self.transaction() as c:
            cur = c.execute(
                "INSERT INTO training_runs (task, dmp_id, config, status, steps, created, updated)"
                " VALUES (?, ?, ?, ?, 0, ?, ?)",
                (task, dmp_id, _json(dict(config), "training config"), status, now, now))
            return int(cur.lastrowid)

    def update_training_run(
        self, run_id: int, *, status: str | None = None, steps: int | None = None,
        config: Mapping[str, Any] | None = None,
    ) -> None:
        """Change a run's status, step count and/or config; ``updated`` is set to now."""
        sets, args = ["updated = ?"], [_now()]
        for col, val in (("status", status), ("steps", steps), ("config", config)):
            if val is not None:
                sets.append(f"{col} = ?")
                args.append(_json(dict(val), "training config") if col == "config" else val)
        with self.transaction() as c:
            if c.execute(f"UPDATE training_runs SET {', '.join(sets)} WHERE id = ?",
                         [*args, run_id]).rowcount == 0:
                raise NotFoundError(f"no training run with id {run_id}")

    def add_training_cpu(self, run_id: int, seconds: float) -> None:
        """Add ``seconds`` of CPU time to the run's ``cpu_seconds`` (a resumed training adds
        its session's to the earlier sessions')."""
        if not seconds >= 0:
            raise ValueError(f"CPU-seconds must be >= 0, got {seconds}")
        with self.transaction() as c:
            if c.execute("UPDATE training_runs SET cpu_seconds = COALESCE(cpu_seconds, 0) + ? "
                         "WHERE id = ?", (float(seconds), run_id)).rowcount == 0:
                raise NotFoundError(f"no training run with id {run_id}")

    def get_training_run(self, run_id: int) -> dict[str, Any]:
        """One training run, ``config`` decoded."""
        run = dict(self._one("SELECT * FROM training_runs WHERE id = ?", (run_id,),
                             "training run"))
        run["config"] = json.loads(run["config"])
        return run

    def list_training_runs(self) -> list[dict[str, Any]]:
        """Every training run, ``config`` decoded, by id."""
        runs = [dict(r) for r in self._conn.execute("SELECT * FROM training_runs ORDER BY id")]
        for r in runs:
            r["config"] = json.loads(r["config"])
        return runs

    def add_checkpoint(self, run_id: int, step: int, path: str | Path) -> int:
        """Record a saved policy of a run; returns its id (the ``policy_id`` of episodes)."""
        with self.transaction() as c:
            cur = c.execute(
                "INSERT INTO checkpoints (run_id, step, path, created) VALUES (?, ?, ?, ?)",
                (run_id, int(step), str(path), _now()))
            return int(cur.lastrowid)

    def get_checkpoint(self, checkpoint_id: int) -> dict[str, Any]:
        """One checkpoint (``id, run_id, step, path, created``); ``NotFoundError`` if absent."""
        return dict(self._one("SELECT * FROM checkpoints WHERE id = ?", (checkpoint_id,),
                              "checkpoint"))

    def list_checkpoints(self, run_id: int) -> list[dict[str, Any]]:
        """The run's checkpoints by step (then id)."""
        return [dict(r) for r in self._conn.execute(
            "SELECT * FROM checkpoints WHERE run_id = ? ORDER BY step, id", (run_id,))]

    def latest_checkpoint(self, run_id: int) -> dict[str, Any] | None:
        """The run's checkpoint with the highest step (latest on ties), or ``None``."""
        row = self._conn.execute(
            "SELECT * FROM checkpoints WHERE run_id = ? ORDER BY step DESC, id DESC LIMIT 1",
            (run_id,)).fetchone()
        return None if row is None else dict(row)

    def add_learning_curve_rows(
        self, run_id: int, rows: Iterable[Mapping[str, Any] | Sequence[Any]]
    ) -> int:
        """Append learning-curve rows ``(step, episode, ret, success, length)`` (tuples or
        mappings with those keys) in one transaction; returns how many."""
        keys = ("step", "episode", "ret", "success", "length")
        values = []
        for r in rows:
            v = [r[k] for k in keys] if isinstance(r, Mapping) else list(r)
            if len(v) != len(keys):
                raise StoreError(f"a learning-curve row has {', '.join(keys)}; got {r!r}")
            values.append((run_id, int(v[0]), int(v[1]), float(v[2]), int(bool(v[3])),
                           int(v[4])))
        with self.transaction() as c:
            c.executemany(
                "INSERT INTO learning_curve (run_id, step, episode, ret, success, length) "
                "VALUES (?, ?, ?, ?, ?, ?)", values)
        return len(values)

    def learning_curve(self, run_id: int) -> dict[str, np.ndarray]:
        """A run's learning curve as arrays ``step, episode, ret, success, length``, by step."""
        rows = self._conn.execute(
            "SELECT step, episode, ret, success, length FROM learning_curve WHERE run_id = ? "
            "ORDER BY step, episode", (run_id,)).fetchall()
        cols = list(zip(*rows, strict=True)) if rows else [(), (), (), (), ()]
        names = ("step", "episode", "ret", "success", "length")
        types = (np.int64, np.int64, np.float64, bool, np.int64)
        return {n: np.array(c, dtype=ty) for n, c, ty in zip(names, cols, types, strict=True)}


def _sample_rows(demo_id: int, data: np.ndarray) -> Iterator[tuple]:
    """Rows for ``demo_samples``; ``tolist()`` gives Python floats, exactly the float64 values."""
    for i, row in enumerate(data.tolist()):
        yield (demo_id, i, *row)
