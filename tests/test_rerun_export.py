"""``contact-skills export --rerun``: a stored episode's full-rate record (a compact one re-run and
hash-checked) and a demonstration as rerun recordings, read back through rerun's own reader
(``rerun.chunk.RrdReader``)."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from recordings import stored_schedule_episode

from contact_skills.cli.app import app
from contact_skills.experiments.rerun_export import ENTITIES
from contact_skills.storage.store import Store

runner = CliRunner()

SECONDS = 2.0  # the peg demonstration's first 2 s: free-space approach
PERIOD = 7  # the schedule asks every 7 cycles: its requests are not the record's rows


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A store with a short simulated peg-in-hole episode (compact) under a threshold schedule
    that asks every 7 cycles, the same episode as if it had run on a real robot (full rate),
    and its demonstration."""
    got = stored_schedule_episode(tmp_path_factory.mktemp("rerun") / "cs.db", SECONDS, PERIOD)
    with Store(got["db"]) as s:
        assert not s.get_episode(got["episode"], with_arrays=False).full_rate
    return {**got, "F_d": got.pop("dmp").rollout(dt=1e-3).wrenches}


def _run(*args, ok=True):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.stderr
    assert (result.exit_code == 0) == ok, result.stderr
    return result


def _one_line_error(result, *words):
    err = result.stderr
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, err


def _needs_rerun() -> None:
    pytest.importorskip("rerun", reason="the viz extra (rerun-sdk) is not installed")


def _read(path) -> dict[str, dict[str, list]]:
    """Each entity's columns as rerun's reader gives them back from the file: its temporal
    chunks' rows concatenated in ``cycle`` order, and its static components (a series' style,
    a path) under ``static:`` names."""
    from rerun.chunk import RrdReader

    (entry,) = RrdReader(path).recordings()
    assert entry.application_id == "contact-skills"
    out: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(path).store().stream().to_chunks():
        columns = out.setdefault(chunk.entity_path.lstrip("/"), {})
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            column = batch.column(name)
            if name == "time":
                column = column.cast("int64")  # a duration in nanoseconds
            key = f"static:{name}" if chunk.is_static else name
            columns.setdefault(key, []).extend(column.to_pylist())
    for columns in out.values():
        if "cycle" in columns:
            order = np.argsort(columns["cycle"], kind="stable")
            for name, values in columns.items():
                if not name.startswith("static:"):
                    columns[name] = [values[i] for i in order]
    return out


def _rows(columns, component):
    """A component's rows as an array (n, width): one instance per row."""
    values = np.asarray(columns[component], float)
    return values.reshape(len(values), -1)


def _f32(a):
    """``a`` as rerun stores a 3-D component (float32), back in float64."""
    return np.asarray(a, np.float32).astype(float)


def test_an_episode_exports_its_full_rate_record(stored, tmp_path):
    """The compact episode is re-run: every entity of the module's list is in the file, each
    per-cycle one with one row per cycle of the full record (more than the store keeps), on
    the time and cycle timelines, holding the record's own values; the requests are the
    schedule's, every 7th cycle; the outcome is one event at the last cycle."""
    _needs_rerun()
    db, r = stored["db"], stored["result"]
    record, n = r.record, len(stored["result"].record)
    out = tmp_path / "episode.rrd"
    got = json.loads(_run("export", "--episode", stored["episode"], "--rerun", out, "--db", db,
                          "--json").stdout)
    with Store(db) as s:
        kept = len(s.get_episode(stored["episode"]).arrays["t"])
    assert kept < n and got["rows"] == n and got["verified"] == "the stored hash"
    data = _read(out)
    assert set(data) == set(ENTITIES) | {"__properties"}
    cycles = np.arange(n)
    for entity in ("world/tcp/measured", "world/tcp/commanded", "force/F_ext", "force/F_d",
                   "moment/M_ext", "moment/M_d", "K_p/in_force", "K_o/in_force"):
        assert np.array_equal(data[entity]["cycle"], cycles), entity
        assert np.array_equal(data[entity]["time"], np.round(record.t * 1e9)), entity
    measured, commanded = data["world/tcp/measured"], data["world/tcp/commanded"]
    # rerun keeps 3-D components as float32, and quaternions scalar last
    assert np.array_equal(_rows(measured, "Transform3D:translation"), _f32(record.p))
    assert np.array_equal(_rows(measured, "Transform3D:quaternion"),
                          _f32(record.q[:, [1, 2, 3, 0]]))
    assert np.array_equal(_rows(commanded, "Transform3D:translation"), _f32(record.p_c))
    assert np.array_equal(_rows(commanded, "Transform3D:quaternion"),
                          _f32(record.q_c[:, [1, 2, 3, 0]]))
    for which, p in (("measured", record.p), ("commanded", record.p_c)):  # one strip, every cycle
        (strip,) = data[f"world/path/{which}"]["static:LineStrips3D:strips"]
        assert np.array_equal(np.asarray(strip[0], float), _f32(p))
    assert np.array_equal(_rows(data["force/F_ext"], "Scalars:scalars"), record.wrench[:, :3])
    assert np.array_equal(_rows(data["moment/M_ext"], "Scalars:scalars"), record.wrench[:, 3:])
    assert np.array_equal(_rows(data["force/F_d"], "Scalars:scalars"), stored["F_d"][:n, :3])
    assert np.array_equal(_rows(data["moment/M_d"], "Scalars:scalars"), stored["F_d"][:n, 3:])
    assert np.array_equal(_rows(data["K_p/in_force"], "Scalars:scalars"), record.K[:, :3])
    assert np.array_equal(_rows(data["K_o/in_force"], "Scalars:scalars"), record.K[:, 3:])
    requests = np.arange(0, n, PERIOD)
    assert got["requests"] == len(requests) == -(-n // PERIOD)
    for part, cols in (("K_p", slice(0, 3)), ("K_o", slice(3, 6))):
        asked = data[f"{part}/requested"]
        assert np.array_equal(asked["cycle"], requests)
        assert np.array_equal(_rows(asked, "Scalars:scalars"), record.K[requests, cols])
    events = data["events"]
    assert events["cycle"] == [n - 1] and events["time"] == [round(record.t[-1] * 1e9)]
    ((text,),), ((level,),) = events["TextLog:text"], events["TextLog:level"]
    assert text.startswith(f"{record.outcome.value} ") and f"{record.t[-1]:.3f} s" in text
    assert text.endswith(": success" if r.success else ": failure")
    assert level == ("INFO" if r.success else "WARN")
    assert got["bytes"] == out.stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.rrd"]  # no temporary left


def test_a_real_robot_episode_exports_as_stored(stored, tmp_path):
    """Stored at full rate, it is not re-run (there is nothing to verify against), and gives
    the same rows."""
    _needs_rerun()
    out = tmp_path / "real.rrd"
    got = json.loads(_run("export", "--episode", stored["real"], "--rerun", out, "--db",
                          stored["db"], "--json").stdout)
    n = len(stored["result"].record)
    assert got["verified"] is None and got["rows"] == n
    data = _read(out)
    assert len(data["force/F_ext"]["cycle"]) == len(data["world/tcp/commanded"]["cycle"]) == n
    assert len(data["K_p/requested"]["cycle"]) == -(-n // PERIOD)


def test_a_demonstration_exports_its_samples(stored, tmp_path):
    _needs_rerun()
    demo = stored["demonstration"]
    out = tmp_path / "demo.rrd"
    result = _run("export", "--demo", stored["demo"], "--rerun", out, "--db", stored["db"])
    assert str(out) in result.stdout
    data = _read(out)
    assert set(data) == {"__properties", "world/tcp/measured", "world/path/measured",
                         "force/F_ext", "moment/M_ext"}
    n = len(demo.t)
    assert np.array_equal(data["force/F_ext"]["cycle"], np.arange(n))
    assert np.array_equal(_rows(data["world/tcp/measured"], "Transform3D:translation"),
                          _f32(demo.positions))
    assert np.array_equal(_rows(data["moment/M_ext"], "Scalars:scalars"), demo.wrenches[:, 3:])


def test_without_the_extra_the_command_names_it(stored, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun fails
    out = tmp_path / "x.rrd"
    _one_line_error(_run("export", "--episode", stored["episode"], "--rerun", out, "--db",
                         stored["db"], ok=False), "rerun-sdk", 'pip install -e ".[viz]"')
    assert not out.exists()


def test_bad_arguments_are_one_line(stored, tmp_path):
    db, out = stored["db"], tmp_path / "x.rrd"
    _one_line_error(_run("export", "--episode", 99, "--rerun", out, "--db", db, ok=False),
                    "no episode with id 99")
    _one_line_error(_run("export", "--demo", 99, "--rerun", out, "--db", db, ok=False),
                    "no demonstration with id 99")
    _one_line_error(_run("export", "--rerun", out, "--db", db, ok=False), "exactly one")
    _one_line_error(_run("export", "--episode", stored["episode"], "--demo", stored["demo"],
                         "--rerun", out, "--db", db, ok=False), "exactly one")
    assert not list(tmp_path.iterdir())
