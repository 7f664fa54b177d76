"""SQLite store: schema, migrations, lossless round trips, transactional writes."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from contact_skills.core.demonstration import Demonstration
from contact_skills.storage import store as store_mod
from contact_skills.storage.store import (
    SCHEMA_VERSION,
    NotFoundError,
    Store,
    StoreError,
    arrays_to_blob,
    blob_to_arrays,
    blob_to_dmp_arrays,
    dmp_arrays_to_blob,
)


def make_demo(n: int = 100, seed: int = 0) -> Demonstration:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Demonstration(np.cumsum(rng.uniform(1e-3, 2e-3, n)), rng.normal(size=(n, 3)), q,
                         rng.normal(scale=10, size=(n, 6)), task="peg_in_hole", source="test",
                         sample_rate=500.0, notes="a note", meta={"seed": seed})


class FakeDMP:
    """Stand-in with the ContactDMP serialisation interface."""

    def __init__(self, n_basis: int, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.n_basis = n_basis
        self.params = {"n_basis": n_basis, "alpha_z": 1 / 3, "tau": 0.1 + 0.2, "name": "x"}
        self.arrays = {"w_pos": rng.normal(size=(3, n_basis)),
                       "w_ori": rng.normal(size=(3, n_basis)),
                       "centres": np.linspace(0, 1, n_basis), "flags": np.arange(4, dtype=np.int32)}

    def to_arrays(self):
        return self.params, self.arrays

    @classmethod
    def from_arrays(cls, params, arrays):
        d = cls.__new__(cls)
        d.n_basis, d.params, d.arrays = params["n_basis"], params, arrays
        return d


@pytest.fixture
def db(tmp_path) -> Path:
    return tmp_path / "test.db"


def assert_same(a: Demonstration, b: Demonstration) -> None:
    for name in ("t", "positions", "quaternions", "wrenches"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype == np.float64
        assert x.tobytes() == y.tobytes(), name  # bit-exact
    for name in ("task", "source", "sample_rate", "notes", "meta"):
        assert getattr(a, name) == getattr(b, name), name


# --- schema -------------------------------------------------------------------------------------


def test_pragmas_and_schema_version(db):
    with Store(db) as s:
        c = s.connection
        assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert c.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        assert s.schema_version == SCHEMA_VERSION
        tables = set(s.counts())
    assert {"schema_version", "demonstrations", "demo_samples", "dmps", "episodes",
            "training_runs", "checkpoints", "learning_curve"} <= tables


def test_migrations_are_idempotent_on_reopen(db):
    with Store(db) as s:
        demo_id = s.add_demonstration(make_demo())
    for _ in range(3):
        with Store(db) as s:
            versions = [r[0] for r in s.connection.execute("SELECT version FROM schema_version")]
            assert versions == list(range(1, SCHEMA_VERSION + 1))
            assert s.get_demonstration(demo_id).task == "peg_in_hole"


def test_a_new_migration_is_applied_in_order(db, monkeypatch):
    with Store(db) as s:
        s.add_demonstration(make_demo())
    added = store_mod._sql("ALTER TABLE demonstrations ADD COLUMN operator TEXT")
    monkeypatch.setattr(store_mod, "MIGRATIONS", [*store_mod.MIGRATIONS, added])
    monkeypatch.setattr(store_mod, "SCHEMA_VERSION", SCHEMA_VERSION + 1)
    with Store(db) as s:
        assert s.schema_version == SCHEMA_VERSION + 1
        cols = [r[1] for r in s.connection.execute("PRAGMA table_info(demonstrations)")]
        assert "operator" in cols and len(s.list_demonstrations()) == 1
    with Store(db) as s:  # and once only
        assert s.schema_version == SCHEMA_VERSION + 1


def test_a_failing_migration_rolls_back(db, monkeypatch):
    Store(db).close()

    def broken(conn):
        conn.execute("CREATE TABLE half_done (x)")
        raise RuntimeError("boom")

    monkeypatch.setattr(store_mod, "MIGRATIONS", [*store_mod.MIGRATIONS, broken])
    monkeypatch.setattr(store_mod, "SCHEMA_VERSION", SCHEMA_VERSION + 1)
    with pytest.raises(RuntimeError, match="boom"):
        Store(db)
    c = sqlite3.connect(db)
    assert c.execute("SELECT MAX(version) FROM schema_version").fetchone()[0] == SCHEMA_VERSION
    assert c.execute(
        "SELECT COUNT(*) FROM sqlite_master WHERE name = 'half_done'"
    ).fetchone()[0] == 0


def test_newer_schema_is_refused(db):
    Store(db).close()
    c = sqlite3.connect(db)
    c.execute("INSERT INTO schema_version VALUES (?, 'later')", (SCHEMA_VERSION + 1,))
    c.commit()
    c.close()
    with pytest.raises(StoreError, match="newer than this contact-skills supports"):
        Store(db)


def test_create_false_refuses_a_missing_file(db):
    with pytest.raises(StoreError, match="no database at"):
        Store(db, create=False)
    assert not db.exists()


# --- demonstrations -----------------------------------------------------------------------------


def test_demonstration_round_trip_is_lossless(db):
    demo = make_demo()
    with Store(db) as s:
        demo_id = s.add_demonstration(demo)
    with Store(db) as s:
        assert_same(demo, s.get_demonstration(demo_id))
        [row] = s.list_demonstrations()
    assert row["id"] == demo_id and row["n_samples"] == 100 and row["n_dmps"] == 0
    assert row["duration"] == demo.duration and row["sample_rate"] == 500.0


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1),
       scale=st.sampled_from([1e-300, 1e-9, 1.0, 1e6, 1e300]),
       n=st.integers(10, 40))
def test_demonstration_round_trip_is_lossless_for_any_floats(tmp_path, seed, scale, n):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    demo = Demonstration(np.cumsum(rng.uniform(0.5, 1.0, n)) * min(scale, 1e10),
                         rng.normal(size=(n, 3)) * scale, q, rng.normal(size=(n, 6)) * scale)
    with Store(tmp_path / f"h{seed}.db") as s:
        assert_same(demo, s.get_demonstration(s.add_demonstration(demo)))


def test_samples_are_readable_with_plain_sql(db):
    demo = make_demo()
    with Store(db) as s:
        demo_id = s.add_demonstration(demo)
    c = sqlite3.connect(db)
    rows = c.execute("SELECT t, x, y, z, qw, qx, qy, qz, fx, fy, fz, mx, my, mz FROM demo_samples "
                     "WHERE demo_id = ? ORDER BY idx", (demo_id,)).fetchall()
    data = np.array(rows)
    np.testing.assert_array_equal(data[:, 0], demo.t)
    np.testing.assert_array_equal(data[:, 4:8], demo.quaternions)
    np.testing.assert_array_equal(data[:, 8:], demo.wrenches)
    task, n = c.execute("SELECT task, n_samples FROM demonstrations WHERE id = ?",
                        (demo_id,)).fetchone()
    assert (task, n) == ("peg_in_hole", 100)


def test_interrupted_import_leaves_nothing(db, monkeypatch):
    with Store(db) as s:
        s.add_demonstration(make_demo(seed=1))
        before = s.counts()
        real = store_mod._sample_rows

        def failing(demo_id, data):
            for i, row in enumerate(real(demo_id, data)):
                if i == 50:
                    raise KeyboardInterrupt  # e.g. Ctrl-C mid-insert
                yield row

        monkeypatch.setattr(store_mod, "_sample_rows", failing)
        with pytest.raises(KeyboardInterrupt):
            s.add_demonstration(make_demo(seed=2))
        assert s.counts() == before
    with Store(db) as s:
        assert s.counts() == before


def test_database_level_failure_mid_insert_leaves_nothing(db):
    with Store(db) as s:
        before = s.counts()
        s.connection.execute(
            "CREATE TEMP TRIGGER fail_mid BEFORE INSERT ON demo_samples WHEN NEW.idx = 60 "
            "BEGIN SELECT RAISE(ABORT, 'disk on fire'); END")
        with pytest.raises(StoreError, match="disk on fire"):
            s.add_demonstration(make_demo())
        assert s.counts() == before


def test_unknown_ids(db):
    with Store(db) as s:
        with pytest.raises(NotFoundError, match="no demonstration with id 7"):
            s.get_demonstration(7)
        with pytest.raises(NotFoundError, match="no DMP with id 3"):
            s.get_dmp_arrays(3)
        with pytest.raises(NotFoundError, match="no demonstration with id 9"):
            s.add_dmp(FakeDMP(5), 9)
        with pytest.raises(NotFoundError, match="no episode"):
            s.get_episode(1)
        assert isinstance(NotFoundError("x"), LookupError)


# --- DMPs ---------------------------------------------------------------------------------------


def test_dmp_serialisation_round_trip_is_lossless(db):
    with Store(db) as s:
        demo_id = s.add_demonstration(make_demo())
        dmp = FakeDMP(257, seed=3)
        dmp_id = s.add_dmp(dmp, demo_id)
    with Store(db) as s:
        params, arrays = s.get_dmp_arrays(dmp_id)
        assert params == dmp.params
        assert set(arrays) == set(dmp.arrays)
        for k, v in dmp.arrays.items():
            assert arrays[k].dtype == v.dtype and arrays[k].tobytes() == v.tobytes()
        [info] = s.list_dmps()
        assert info["id"] == dmp_id and info["demo_id"] == demo_id and info["n_basis"] == 257
        assert info["task"] == "peg_in_hole" and info["weights_bytes"] > 0
        assert s.dmp_info(dmp_id)["params"] == dmp.params
        assert s.list_demonstrations()[0]["n_dmps"] == 1


def test_non_json_params_are_refused_before_writing(db):
    dmp = FakeDMP(4)
    dmp.params = {"bad": float("nan")}
    with Store(db) as s:
        demo_id = s.add_demonstration(make_demo())
        with pytest.raises(StoreError, match="not JSON-serialisable"):
            s.add_dmp(dmp, demo_id)
        assert s.counts()["dmps"] == 0


def test_contact_dmp_round_trip(db):
    t = np.arange(300) * 1e-3
    from contact_skills.core.spatial import quat_from_rotvec

    demo = Demonstration(t, np.column_stack([0.1 * t, np.sin(t), t**2]),
                         quat_from_rotvec(np.column_stack([t, 0 * t, 0.5 * t])),
                         np.column_stack([np.sin(10 * t)] * 6))
    from contact_skills.dmp import ContactDMP

    dmp = ContactDMP.fit(demo, 20)
    with Store(db) as s:
        dmp_id = s.add_dmp(dmp, s.add_demonstration(demo))
        back = s.get_dmp(dmp_id)
    assert back.n_basis == 20
    p0, a0 = dmp.to_arrays()
    p1, a1 = back.to_arrays()
    assert p0 == p1
    for k in a0:
        np.testing.assert_array_equal(a0[k], a1[k])
    r0, r1 = dmp.rollout(dt=1e-3), back.rollout(dt=1e-3)
    np.testing.assert_array_equal(r0.positions, r1.positions)
    np.testing.assert_array_equal(r0.wrenches, r1.wrenches)


# --- episodes and training ----------------------------------------------------------------------


def test_episode_round_trip(db):
    rng = np.random.default_rng(5)
    arrays = {"t": np.arange(10) * 1e-3, "wrench": rng.normal(size=(10, 6)),
              "stiffness": rng.uniform(20, 2000, size=(10, 6))}
    with Store(db) as s:
        dmp_id = s.add_dmp(FakeDMP(10), s.add_demonstration(make_demo()))
        ep = s.add_episode(dmp_id=dmp_id, task="peg_in_hole", trial=3, seed=42,
                           outcome="error", reason="cartesian_reflex", success=False,
                           stiffness=[800.0, 20.0], offset=0.001, metadata={"k": "v"},
                           arrays=arrays)
        rec = s.get_episode(ep)
        assert (rec.dmp_id, rec.policy_id, rec.trial, rec.seed) == (dmp_id, None, 3, 42)
        assert (rec.outcome, rec.reason, rec.success) == ("error", "cartesian_reflex", False)
        assert rec.stiffness == [800.0, 20.0] and rec.offset == 0.001 and rec.metadata == {"k": "v"}
        for k, v in arrays.items():
            assert rec.arrays[k].tobytes() == v.tobytes()
        assert s.get_episode(ep, with_arrays=False).arrays == {}
        assert [e["id"] for e in s.list_episodes(dmp_id=dmp_id, policy_id=None)] == [ep]
        assert s.list_episodes(outcome="finished") == []
        with pytest.raises(StoreError, match="outcome must be one of"):
            s.add_episode(dmp_id=dmp_id, task="x", trial=0, outcome="crashed", success=False)
        with pytest.raises(StoreError, match="FOREIGN KEY"):
            s.add_episode(dmp_id=999, task="x", trial=0, outcome="finished", success=True)
        assert s.counts()["episodes"] == 1


def test_training_tables(db):
    with Store(db) as s:
        dmp_id = s.add_dmp(FakeDMP(10), s.add_demonstration(make_demo()))
        run = s.add_training_run(task="adhesive_strip", dmp_id=dmp_id, config={"lr": 3e-4})
        assert s.latest_checkpoint(run) is None
        s.add_checkpoint(run, 1000, "ckpt/1000.zip")
        c2 = s.add_checkpoint(run, 2000, "ckpt/2000.zip")
        s.add_checkpoint(run, 1500, "ckpt/1500.zip")
        assert s.latest_checkpoint(run)["id"] == c2
        s.update_training_run(run, status="finished", steps=2000)
        got = s.get_training_run(run)
        assert (got["status"], got["steps"], got["config"]) == ("finished", 2000, {"lr": 3e-4})
        assert got["updated"] >= got["created"]
        assert got["cpu_seconds"] is None  # not measured yet: unknown, not free
        s.add_training_cpu(run, 12.5)
        s.add_training_cpu(run, 0.25)  # a resumed session adds its own
        assert s.get_training_run(run)["cpu_seconds"] == 12.75
        with pytest.raises(ValueError, match="CPU-seconds must be >= 0, got -1.0"):
            s.add_training_cpu(run, -1.0)
        with pytest.raises(NotFoundError, match=f"no training run with id {run + 1}"):
            s.add_training_cpu(run + 1, 1.0)
        assert s.add_learning_curve_rows(run, [(10, 0, -1.5, 0, 100),
                                               {"step": 20, "episode": 1, "ret": 2.5,
                                                "success": True, "length": 90}]) == 2
        lc = s.learning_curve(run)
        np.testing.assert_array_equal(lc["step"], [10, 20])
        np.testing.assert_array_equal(lc["ret"], [-1.5, 2.5])
        np.testing.assert_array_equal(lc["success"], [False, True])
        ep = s.add_episode(dmp_id=dmp_id, policy_id=c2, task="adhesive_strip", trial=0,
                           outcome="finished", success=True)
        assert s.get_episode(ep).policy_id == c2
        with pytest.raises(NotFoundError):
            s.update_training_run(run + 1, status="x")
        with pytest.raises(StoreError):
            s.add_learning_curve_rows(run, [(1, 2, 3.0)])
        assert len(s.learning_curve(run)["step"]) == 2
        assert [r["id"] for r in s.list_training_runs()] == [run]


def test_blob_helpers():
    a = {"x": np.arange(5.0), "m": np.eye(3, dtype=np.float32)}
    b = blob_to_arrays(arrays_to_blob(a))
    assert all(b[k].dtype == a[k].dtype and np.array_equal(b[k], a[k]) for k in a)


def test_dmp_blob_carries_its_params(db, tmp_path):
    """One DMP format: the store's weights blob holds the params too, and a DMP file
    (persistence.save_dmp) is that blob."""
    from contact_skills.storage.persistence import load_dmp, save_dmp

    dmp = FakeDMP(7, seed=1)
    params, arrays = blob_to_dmp_arrays(dmp_arrays_to_blob(dmp.params, dmp.arrays))
    assert params == dmp.params and set(arrays) == set(dmp.arrays)
    assert all(arrays[k].tobytes() == v.tobytes() for k, v in dmp.arrays.items())
    with pytest.raises(StoreError, match="'params'"):
        dmp_arrays_to_blob({}, {"params": np.zeros(1)})
    # a blob from before the params were kept inside takes them from the row
    old = arrays_to_blob(dmp.arrays)
    assert blob_to_dmp_arrays(old, dmp.params)[0] == dmp.params
    with pytest.raises(StoreError, match="no parameters"):
        blob_to_dmp_arrays(old)
    with Store(db) as s:
        dmp_id = s.add_dmp(dmp, s.add_demonstration(make_demo()))
        blob = s.connection.execute("SELECT weights FROM dmps WHERE id = ?",
                                    (dmp_id,)).fetchone()[0]
        s.connection.execute("UPDATE dmps SET params = '{}' WHERE id = ?", (dmp_id,))
        assert s.get_dmp_arrays(dmp_id)[0] == dmp.params  # read from the blob, not the column
    assert blob_to_dmp_arrays(blob)[0] == dmp.params

    from contact_skills.core.examples import synthetic_demonstration
    from contact_skills.dmp import ContactDMP

    real = ContactDMP.fit(synthetic_demonstration(duration=1.0, rate=100.0), 10)
    save_dmp(tmp_path / "d" / "dmp.npz", real)
    assert blob_to_dmp_arrays((tmp_path / "d" / "dmp.npz").read_bytes())[0] == real.to_arrays()[0]
    back = load_dmp(tmp_path / "d" / "dmp.npz")
    r0, r1 = real.rollout(dt=1e-2), back.rollout(dt=1e-2)
    assert r0.positions.tobytes() == r1.positions.tobytes()
    assert r0.wrenches.tobytes() == r1.wrenches.tobytes()
    assert [p.name for p in (tmp_path / "d").iterdir()] == ["dmp.npz"]  # no temporary left


def test_find_demonstration_and_dmp(db):
    with Store(db) as s:
        assert s.find_demonstration("peg_in_hole", "test") is None
        a = s.add_demonstration(make_demo(seed=0))
        b = s.add_demonstration(make_demo(seed=1))
        assert s.find_demonstration("peg_in_hole", "test") == a  # the first
        assert s.find_demonstration("peg_in_hole", "test", seed=1) == b
        assert s.find_demonstration("peg_in_hole", "test", seed=2) is None
        assert s.find_demonstration("peg_in_hole", "other", seed=0) is None
        assert s.find_demonstration("adhesive-strip", "test", seed=0) is None
        assert s.find_dmp(b, 10) is None
        d10 = s.add_dmp(FakeDMP(10), b)
        s.add_dmp(FakeDMP(20), b)
        assert s.add_dmp(FakeDMP(10, seed=1), b) != d10
        fake = FakeDMP(10).params["alpha_z"]
        assert s.find_dmp(b, 10, fake) == d10 and s.find_dmp(a, 10, fake) is None
        assert s.find_dmp(b, 30, fake) is None
        assert s.find_dmp(b, 10) is None  # another phase decay: the paper's alpha_z = 1


def test_cli_and_store_default_database_agree():
    from contact_skills.cli.common import DEFAULT_DB
    assert DEFAULT_DB == store_mod.DEFAULT_DB


def test_grouped_writes_are_all_or_nothing(db):
    with Store(db) as s:
        before = s.counts()
        with pytest.raises(NotFoundError), s.transaction():
            demo_id = s.add_demonstration(make_demo())
            s.add_dmp(FakeDMP(5), demo_id)
            s.add_dmp(FakeDMP(5), demo_id + 100)  # fails: the demonstration goes too
        assert s.counts() == before
        with s.transaction():
            demo_id = s.add_demonstration(make_demo())
            with pytest.raises(StoreError):  # an inner failure rolls back only its savepoint
                s.add_episode(dmp_id=12345, task="x", trial=0, outcome="finished", success=True)
            s.add_dmp(FakeDMP(5), demo_id)
        assert s.counts()["dmps"] == 1 and s.counts()["demonstrations"] == 1


# --- series blobs and compact episodes ----------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(n=st.integers(0, 40), cols=st.integers(1, 5), seed=st.integers(0, 2**16),
       dtype=st.sampled_from(["<f4", "<f8", ">f4", "<i8", "<u2", "|b1"]))
def test_series_blob_is_lossless(n, cols, seed, dtype):
    rng = np.random.default_rng(seed)
    raw = rng.integers(0, 256, size=n * cols * np.dtype(dtype).itemsize, dtype=np.uint8)
    a = raw.view(np.uint8).copy().view(dtype).reshape(n, cols)  # any bit pattern, NaNs included
    series = {"a": a, "t": np.arange(n, dtype=np.float32)}
    back = blob_to_arrays(store_mod.series_to_blob(series))
    assert list(back) == ["a", "t"]
    for k, v in series.items():
        assert back[k].dtype == v.dtype and back[k].shape == v.shape
        assert back[k].tobytes() == v.tobytes()


def test_series_blob_is_smaller_than_savez_on_a_noisy_record():
    rng = np.random.default_rng(0)
    t = np.arange(5000) * 1e-3
    record = {"t": t.astype(np.float32),
              "wrench": (np.sin(t)[:, None] + rng.normal(scale=0.1, size=(5000, 6))
                         ).astype(np.float32)}
    assert len(store_mod.series_to_blob(record)) < len(arrays_to_blob(record))
    with pytest.raises(StoreError, match="time axis"):
        store_mod.series_to_blob({"x": np.float32(1.0)})


def test_compact_episode_needs_its_hash_and_settings(db):
    arrays = {"cycle": np.array([0, 10], dtype=np.uint32), "t": np.array([0.0, 0.01])}
    with Store(db) as s:
        dmp_id = s.add_dmp(FakeDMP(10), s.add_demonstration(make_demo()))
        for missing in ({"record_hash": "ab" * 32}, {"regeneration": {"options": {}}}):
            with pytest.raises(StoreError, match="compact episode needs"):
                s.add_episode(dmp_id=dmp_id, task="x", trial=0, outcome="finished",
                              success=True, arrays=arrays, full_rate=False, **missing)
        assert s.counts()["episodes"] == 0
        ep = s.add_episode(dmp_id=dmp_id, task="x", trial=0, outcome="finished", success=True,
                           arrays=arrays, full_rate=False, n_cycles=11, record_hash="ab" * 32,
                           regeneration={"options": {}})
        got = s.get_episode(ep)
        assert (got.full_rate, got.n_cycles, got.record_hash) == (False, 11, "ab" * 32)
        assert got.regeneration == {"options": {}}
        assert s.list_episodes()[0]["full_rate"] is False
        assert s.episode_bytes(ep) > len(store_mod.series_to_blob(arrays))
