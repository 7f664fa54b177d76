"""The contact-skills command line: JSON output, one-line errors, store left unchanged on error."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from recordings import recorded

from contact_skills.cli.app import app
from contact_skills.core.demonstration import COLUMNS, Demonstration
from contact_skills.core.spatial import quat_from_rotvec
from contact_skills.storage.store import Store

runner = CliRunner()


@dataclass
class Reference:
    t: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    wrenches: np.ndarray


class StandInDMP:
    """The ContactDMP interface the CLI uses, fitted exactly (used while the real one is absent)."""

    fail_at: int | None = None

    def __init__(self, n_basis: int, arrays: dict[str, np.ndarray]) -> None:
        self.n_basis, self.arrays = n_basis, arrays

    @classmethod
    def fit(cls, demo: Demonstration, n_basis: int) -> StandInDMP:
        if n_basis == cls.fail_at:
            raise RuntimeError("solver blew up")
        return cls(n_basis, {"t": demo.t - demo.t[0], "p": demo.positions,
                             "q": demo.quaternions, "w": demo.wrenches})

    def rollout(self, dt: float = 1e-3) -> Reference:
        a = self.arrays
        return Reference(a["t"], a["p"] + 1e-3, a["q"], a["w"])  # 1 mm off, exactly

    def to_arrays(self):
        return {"n_basis": self.n_basis}, self.arrays

    @classmethod
    def from_arrays(cls, params, arrays):
        return cls(params["n_basis"], arrays)


@pytest.fixture(autouse=True)
def stand_in_dmp(monkeypatch):
    """The real ContactDMP once it exists, else the stand-in."""
    import contact_skills.dmp as dmp_mod

    StandInDMP.fail_at = None
    if not hasattr(dmp_mod, "ContactDMP"):
        monkeypatch.setattr(dmp_mod, "ContactDMP", StandInDMP, raising=False)
    return dmp_mod.ContactDMP


@pytest.fixture
def failing_dmp(monkeypatch):
    """Always the stand-in, whose fit can be made to fail."""
    import contact_skills.dmp as dmp_mod

    monkeypatch.setattr(dmp_mod, "ContactDMP", StandInDMP, raising=False)
    return StandInDMP


@pytest.fixture
def csv_file(tmp_path) -> Path:
    n = 300
    t = np.arange(n) * 1e-3
    demo = Demonstration(t, np.column_stack([0.4 + 0.1 * t, 0 * t, 0.3 - 0.1 * t]),
                         quat_from_rotvec(np.column_stack([0 * t, 0.2 * t, 0 * t])),
                         np.column_stack([np.sin(20 * t), 0 * t, -5 + t, 0 * t, 0 * t, 0 * t]))
    demo.to_csv(tmp_path / "demo.csv")
    return tmp_path / "demo.csv"


@pytest.fixture
def db(tmp_path) -> Path:
    return tmp_path / "cs.db"


def run(*args: str, ok: bool = True):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.stderr
    if ok:
        assert result.exit_code == 0, result.stderr
    return result


def run_json(*args: str) -> dict:
    out = run(*args, "--json").stdout
    assert out.count("\n") == 1  # one object, one line
    return json.loads(out)


def fail(*args: str, words: tuple[str, ...] = ()) -> str:
    result = run(*args, ok=False)
    assert result.exit_code != 0
    err = result.stderr
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert result.stdout == ""
    for w in words:
        assert w in err, (w, err)
    return err


def counts(db: Path) -> dict[str, int]:
    with Store(db) as s:
        return s.counts()


def bad_csv(csv_file: Path, line: int, col: str, value: str) -> Path:
    lines = csv_file.read_text().splitlines()
    fields = lines[line - 1].split(",")
    fields[COLUMNS.index(col)] = value
    lines[line - 1] = ",".join(fields)
    bad = csv_file.with_name("bad.csv")
    bad.write_text("\n".join(lines) + "\n")
    return bad


# --- import / list / show -----------------------------------------------------------------------


def test_import_json_reports_id_and_stores(csv_file, db):
    out = run_json("import", csv_file, "--task", "peg_in_hole", "--db", db)
    assert isinstance(out["id"], int)
    assert out["n_samples"] == 300 and out["task"] == "peg_in_hole" and out["sample_rate"] == 1000
    with Store(db) as s:
        np.testing.assert_array_equal(s.get_demonstration(out["id"]).t,
                                      Demonstration.from_csv(csv_file).t)
    listing = run_json("list", "--db", db)
    assert [d["id"] for d in listing["demonstrations"]] == [out["id"]] and listing["dmps"] == []
    shown = run_json("show", out["id"], "--db", db)
    assert shown["id"] == out["id"] and shown["n_samples"] == 300
    assert shown["channels"]["fz"]["min"] == -5.0


def test_human_output(csv_file, db):
    assert "imported" in run("import", csv_file, "--db", db).stdout
    out = run("list", "--db", db).stdout
    assert "Demonstrations" in out and "DMPs" in out
    assert "Channels" in run("show", "1", "--db", db).stdout


@pytest.mark.parametrize("line, col, value, words", [
    (40, "fy", "nan", ("line 40", "fy is NaN")),
    (41, "t", "0.001", ("line 41", "time goes backwards")),
    (12, "qw", "3.0", ("line 12", "quaternion norm")),
    (7, "x", "oops", ("line 7", "'oops' is not a number")),
])
def test_bad_csv_is_one_line_and_leaves_the_store_unchanged(csv_file, db, line, col, value, words):
    run("import", csv_file, "--db", db)
    before = counts(db)
    bad = bad_csv(csv_file, line, col, value)
    fail("import", bad, "--db", db, "--json", words=(str(bad), *words))
    assert counts(db) == before


def test_bad_layout_gap_and_length_leave_the_store_unchanged(csv_file, db):
    run("import", csv_file, "--db", db)
    before = counts(db)
    lines = csv_file.read_text().splitlines()
    cases = {
        "header.csv": ([lines[0].replace(",qz", "")] + lines[1:], ("line 1", "missing column")),
        "row.csv": (lines[:9] + [lines[9] + ",1.0"] + lines[10:], ("line 10", "got 15")),
        "few.csv": (lines[:6], ("line 6", "only 5 samples")),
        "gap.csv": (lines[:100] + lines[120:], ("line 101", "irregular sampling", "gap")),
    }
    for name, (content, words) in cases.items():
        bad = csv_file.with_name(name)
        bad.write_text("\n".join(content) + "\n")
        fail("import", bad, "--db", db, words=(name, *words))
    assert counts(db) == before


def test_bad_csv_does_not_create_a_database(csv_file, db):
    fail("import", bad_csv(csv_file, 5, "mz", "inf"), "--db", db, words=("infinite",))
    assert not db.exists()


def test_missing_file(db, tmp_path):
    fail("import", tmp_path / "nope.csv", "--db", db, words=("nope.csv", "cannot read file"))


def test_unknown_ids_and_bad_arguments(csv_file, db):
    run("import", csv_file, "--db", db)
    before = counts(db)
    fail("show", "99", "--db", db, words=("no demonstration with id 99",))
    fail("show", "--dmp", "5", "--db", db, words=("no DMP with id 5",))
    fail("show", "--db", db, words=("give a demonstration ID or --dmp ID",))
    fail("fit", "--demo", "42", "--basis", "10", "--db", db, words=("no demonstration with id 42",))
    fail("fit", "--demo", "1", "--basis", "0", "--db", db, words=("--basis", "1"))
    fail("fit", "--demo", "1", "--db", db, words=("Missing option '--basis'",))
    fail("fit", "--demo", "one", "--basis", "3", "--db", db, words=("--demo", "integer"))
    fail("frobnicate", words=("No such command",))
    assert counts(db) == before


def test_read_commands_do_not_create_a_database(db):
    fail("list", "--db", db, words=("no database at",))
    fail("fit", "--demo", "1", "--basis", "5", "--db", db, words=("no database at",))
    assert not db.exists()


def test_not_a_database(tmp_path):
    junk = tmp_path / "junk.db"
    junk.write_text("this is not sqlite" * 100)
    fail("list", "--db", junk, words=("cannot open database",))


# --- fit ----------------------------------------------------------------------------------------


def test_fit_json_reports_id_and_errors(csv_file, db, stand_in_dmp):
    demo_id = run_json("import", csv_file, "--db", db)["id"]
    out = run_json("fit", "--demo", demo_id, "--basis", "15", "--db", db)
    assert isinstance(out["id"], int) and out["demo_id"] == demo_id and out["n_basis"] == 15
    for k in ("position_rmse", "orientation_rmse", "force_rmse", "torque_rmse", "fit_seconds"):
        assert np.isfinite(out[k]) and out[k] >= 0, k
    if stand_in_dmp is StandInDMP:
        assert out["position_rmse"] == pytest.approx(np.sqrt(3) * 1e-3)
        assert out["force_rmse"] == 0.0
    shown = run_json("show", "--dmp", out["id"], "--db", db)
    assert shown["id"] == out["id"] and shown["n_basis"] == 15 and shown["arrays"]
    assert run_json("list", "--db", db)["dmps"][0]["id"] == out["id"]
    assert "DMP" in run("show", "--dmp", out["id"], "--db", db).stdout


def test_failing_fit_leaves_the_store_unchanged(csv_file, db, failing_dmp):
    run("import", csv_file, "--db", db)
    before = counts(db)
    StandInDMP.fail_at = 7
    err = fail("fit", "--demo", "1", "--basis", "7", "--db", db, words=("solver blew up",))
    assert "internal error (RuntimeError" in err
    assert counts(db) == before


# --- example ------------------------------------------------------------------------------------


def test_example_json(db, stand_in_dmp):
    out = run_json("example", "--basis", "10", "--basis", "20", "--db", db)
    assert isinstance(out["id"], int) and out["demo_id"] == out["id"]
    assert [f["n_basis"] for f in out["fits"]] == [10, 20]
    assert out["dmp_ids"] == [f["id"] for f in out["fits"]]
    assert out["task"] == "peg_in_hole" and out["meta"]["file"].endswith(".csv")
    with Store(db) as s:
        assert len(s.list_demonstrations()) == 1 and len(s.list_dmps()) == 2
        from contact_skills.core.examples import synthetic_demonstration

        ref = synthetic_demonstration(seed=0)
        got = s.get_demonstration(out["id"])
        np.testing.assert_array_equal(got.positions, ref.positions)  # CSV path is lossless
        np.testing.assert_array_equal(got.wrenches, ref.wrenches)


def test_example_table(db):
    out = run("example", "--basis", "10", "--db", db).stdout
    assert "DMP fit against the demonstration" in out and "RMSE" in out and "[mm]" in out


def test_example_failure_leaves_the_store_unchanged(db, failing_dmp):
    run("example", "--basis", "5", "--db", db)
    before = counts(db)
    StandInDMP.fail_at = 30
    fail("example", "--basis", "10", "--basis", "30", "--db", db, words=("solver blew up",))
    assert counts(db) == before


# --- demo / execute -----------------------------------------------------------------------------


def test_demo_fit_execute_round_trip(db):
    """Record, fit, execute two trials on two workers: every episode stored, arrays readable
    back, the same as the trials run one by one in this process."""
    from contact_skills.runtime import FixedStiffness, failure_label, run_trial
    from contact_skills.storage.persistence import load_record
    from contact_skills.tasks import peg_in_hole as P

    task, paper = P.PegInHole(), FixedStiffness(P.STIFFNESS)

    demo = run_json("demo", "peg-in-hole", "--seed", "0", "--db", db)
    assert isinstance(demo["id"], int) and demo["task"] == "peg-in-hole"
    assert demo["samples"] == round(demo["duration"] * 1000) + 1 and demo["duration"] > 10
    dmp_id = run_json("fit", "--demo", demo["id"], "--basis", "100", "--db", db)["id"]
    out = run_json("execute", "--dmp", dmp_id, "--stiffness", "600,13", "--trials", "2",
                   "--workers", "2", "--seed", "1", "--db", db)
    assert out["trials"] == 2 and out["dmp"] == dmp_id and out["task"] == "peg-in-hole"
    assert out["stiffness"] == [600.0] * 3 + [13.0] * 3 and out["offset"] == [0.0, 0.0, 0.0]
    assert out["successes"] + sum(out["failures"].values()) == 2
    assert out["success_rate"] == out["successes"] / 2
    assert out["wrench_cutoff"] is None  # the default: no controller-side low-pass, stated
    assert all(kind.startswith(("finished: ", "terminated: ", "error: "))
               for kind in out["failures"])
    with Store(db) as s:
        # stored as they finish (any order); the output lists them by trial
        assert sorted(e["id"] for e in s.list_episodes(dmp_id=dmp_id)) == sorted(out["episode_ids"])
        dmp = s.get_dmp(dmp_id)
        for trial, episode_id in enumerate(out["episode_ids"]):
            stored = s.get_episode(episode_id)
            assert stored.trial == trial
            # a simulated episode is stored compact: float32 signals at the kept cycles
            assert {a.dtype for k, a in stored.arrays.items() if k != "cycle"} == {
                np.dtype(np.float32)}
            assert stored.metadata["condition"] == "fixed" and stored.metadata["n_basis"] == 100
            record = load_record(s, episode_id)
            again = run_trial(task, dmp, paper, seed=1, trial=trial)
            assert not record.meta["full_rate"] and record.meta["n_cycles"] == len(again.record)
            assert (record.outcome.value, record.reason, record.meta["success"]) == (
                again.outcome, again.reason, again.success)
            assert stored.metadata["info"] == again.info
            assert stored.metadata["verdict"] == again.verdict
            kept = np.asarray(record.meta["cycles"])
            for name, a in again.record.arrays().items():
                np.testing.assert_array_equal(getattr(record, name), a[kept].astype(np.float32))
        kinds = Counter(failure_label(e["outcome"], e["reason"] or None, False,
                                      e["metadata"]["verdict"])
                        for e in s.list_episodes(success=False))
    assert out["failures"] == dict(kinds)

    table = run("execute", "--dmp", dmp_id, "--stiffness", "600,600,600,13,13,13", "--trials", "1",
                "--offset-y", "0.001", "--condition", "offset", "--db", db).stdout
    words = " ".join(table.split())  # the title wraps at the table's width
    assert "success rate" in words and "offset y 1 mm" in words and "K = 600,13" in words
    with Store(db) as s:
        last = s.list_episodes()[-1]
    assert last["id"] == max(out["episode_ids"]) + 1 and last["offset"] == pytest.approx(0.001)
    assert last["metadata"]["offset"] == [0.0, 0.001, 0.0]
    assert last["metadata"]["condition"] == "offset"


def test_demo_of_an_unknown_task(db):
    fail("demo", "nope", "--db", db, words=("unknown task 'nope'", "known: ", "peg-in-hole"))
    assert not db.exists()


@pytest.mark.parametrize("stiffness, words", [
    ("600", ("--stiffness", "'Kp,Ko' or six")),
    ("600,13,1", ("got '600,13,1'",)),
    ("600,x", ("'Kp,Ko' or six",)),
    ("5000,13", ("outside the gain limits", "[20, 2000] N/m", "[1, 40] Nm/rad")),
    ("600,0.5", ("outside the gain limits",)),
    ("600,600,10,13,13,13", ("outside the gain limits",)),
    ("nan,13", ("outside the gain limits",)),
])
def test_bad_stiffness_is_one_line_and_stores_nothing(csv_file, db, stiffness, words):
    run("import", csv_file, "--task", "peg-in-hole", "--db", db)
    run("fit", "--demo", "1", "--basis", "10", "--db", db)
    before = counts(db)
    fail("execute", "--dmp", "1", "--stiffness", stiffness, "--trials", "2", "--db", db,
         words=words)
    assert counts(db) == before


def test_execute_argument_errors_store_nothing(csv_file, db):
    run("import", csv_file, "--task", "peg_in_hole", "--db", db)
    run("fit", "--demo", "1", "--basis", "10", "--db", db)
    before = counts(db)
    fail("execute", "--dmp", "1", "--stiffness", "600,13", "--db", db,
         words=("DMP 1 was fitted to a 'peg_in_hole' demonstration", "known: ", "peg-in-hole"))
    fail("execute", "--dmp", "9", "--stiffness", "600,13", "--db", db, words=("no DMP with id 9",))
    fail("execute", "--dmp", "1", "--stiffness", "600,13", "--trials", "0", "--db", db,
         words=("--trials",))
    fail("execute", "--dmp", "1", "--stiffness", "600,13", "--workers", "0", "--db", db,
         words=("--workers",))
    fail("execute", "--dmp", "1", "--stiffness", "600,13", "--offset-y", "inf", "--db", db,
         words=("--offset-y", "finite"))
    for bad in ("1,2", "0,0,x", "0,inf,0"):
        fail("execute", "--dmp", "1", "--stiffness", "600,13", "--goal-offset", bad, "--db", db,
             words=("--goal-offset", "three comma-separated numbers"))
    fail("execute", "--dmp", "1", "--db", db, words=("exactly one of --stiffness and --policy",))
    fail("execute", "--dmp", "1", "--stiffness", "600,13", "--policy", "1", "--db", db,
         words=("exactly one of",))
    fail("execute", "--dmp", "1", "--stiffness", "600,13", "--wrench-cutoff", "-1", "--db", db,
         words=("--wrench-cutoff",))
    fail("execute", "--dmp", "1", "--stiffness", "600,13", "--wrench-cutoff", "nan", "--db", db,
         words=("--wrench-cutoff",))
    # a policy runs with its training run's low-pass: any explicit value is refused, the
    # default's too
    for cutoff in ("50", "0", "20"):
        fail("execute", "--dmp", "1", "--policy", "1", "--wrench-cutoff", cutoff, "--db", db,
             words=("--wrench-cutoff", "settings of its training run"))
    assert counts(db) == before


def test_execute_with_an_unknown_policy_stores_nothing(csv_file, db):
    run("import", csv_file, "--task", "peg-in-hole", "--db", db)
    run("fit", "--demo", "1", "--basis", "10", "--db", db)
    before = counts(db)
    fail("execute", "--dmp", "1", "--policy", "7", "--db", db, words=("no checkpoint with id 7",))
    assert counts(db) == before


def test_check_flags_a_jump_and_passes_a_smooth_reference(db, monkeypatch, tmp_path):
    """``check`` passes the teacher's smooth reference (exit 0, OK) and flags the same reference
    with a 1 mm jump (exit 1, a FAIL verdict naming the libfranka error)."""
    from contact_skills.dmp import ContactDMP, Reference

    run("demo", "peg-in-hole", "--seed", "0", "--db", db)
    run("fit", "--demo", "1", "--basis", "100", "--db", db)
    smooth = run_json("check", "--dmp", "1", "--db", db, "--plot", tmp_path / "ok.png")
    assert smooth["ok"] is True and (tmp_path / "ok.png").stat().st_size > 0
    with Store(db) as s:
        real = s.get_dmp(1).rollout()
    pos = real.positions.copy()
    pos[len(pos) // 2:, 0] += 0.001
    jump = Reference(t=real.t.copy(), positions=pos, quaternions=real.quaternions.copy(),
                     wrenches=real.wrenches.copy())
    monkeypatch.setattr(ContactDMP, "rollout", lambda self, *a, **k: jump)
    result = run("check", "--dmp", "1", "--db", db, ok=False)
    assert result.exit_code == 1 and result.stdout.startswith("FAIL")
    assert "discontinuity" in result.stdout


# --- packaging ----------------------------------------------------------------------------------


def test_cli_import_is_light():
    # numpy arrives with gymnasium, whose registry `import contact_skills` fills (issue 10);
    # the heavy parts stay out until a command needs them
    code = ("import sys, contact_skills.cli.app; "
            "print(sorted(m for m in ('scipy', 'mujoco', 'torch', 'sqlite3', 'numba') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_runs_as_a_program(tmp_path):
    out = subprocess.run([sys.executable, "-m", "contact_skills.cli", "list", "--db",
                          str(tmp_path / "x.db")], capture_output=True, text=True, check=False)
    assert out.returncode == 1 and out.stderr.startswith("error: no database at")
    assert "Traceback" not in out.stderr


# --- show --episode ------------------------------------------------------------------------------


def test_show_episode_summary_and_verified_full_record(db):
    """show --episode prints the summary of a compact episode; --full re-runs it and verifies
    the record against the stored hash, and refuses one whose stored hash does not match."""
    from dataclasses import replace

    from contact_skills.dmp import ContactDMP
    from contact_skills.runtime import FixedStiffness, get_task, run_trials
    from contact_skills.storage.persistence import save

    task, demo = get_task("peg-in-hole"), recorded("peg-in-hole")
    dmp, K = ContactDMP.fit(demo, 100), (600.0,) * 3 + (13.0,) * 3
    (r,) = run_trials(task, dmp, FixedStiffness(K), [0], seed=0)
    tampered = r.record.p.copy()
    tampered[-1, 0] += 1e-6
    with Store(db) as s:
        dmp_id = s.add_dmp(dmp, s.add_demonstration(demo))
        r = replace(r, spec=replace(r.spec, dmp_id=dmp_id, condition="fixed"))
        good = save(s, r)
        bad = save(s, replace(r, record=replace(r.record, p=tampered)))

    out = run_json("show", "--episode", good, "--db", db)
    assert (out["id"], out["task"], out["dmp"], out["trial"], out["seed"]) == (
        good, "peg-in-hole", dmp_id, 0, 0)
    assert (out["outcome"], out["reason"], out["success"]) == (r.outcome, r.reason, r.success)
    assert out["form"] == "compact" and out["cycles"] == len(r.record) > out["samples"]
    assert out["source"] == "simulated" and len(out["record_hash"]) == 64
    assert 0 < out["bytes"] < 30_000 and "verified" not in out

    words = " ".join(run("show", "--episode", good, "--full", "--db", db).stdout.split())
    assert f"full {len(r.record)}-cycle record regenerated and verified against the stored " \
        "hash" in words
    fail("show", "--episode", bad, "--full", "--db", db, words=("re-ran differently",))
    fail("show", "--episode", "99", "--db", db, words=("no episode with id 99",))
    fail("show", "--full", "--dmp", dmp_id, "--db", db, words=("--full", "--episode"))
    fail("show", "1", "--episode", good, "--db", db, words=("exactly one",))


@pytest.mark.parametrize("value", ["3,0", "1", "a,b", "0,inf"])
def test_train_rejects_a_bad_offset_range_before_any_work(db, value):
    fail("train", "--offset-range", value, "--db", db, words=("--offset-range",))
    assert not db.exists()


def test_train_rejects_an_unknown_reward_scale_before_any_work(db):
    fail("train", "--reward-scale", "sensor", "--db", db,
         words=("--reward-scale", "paper, termination"))
    assert not db.exists()


def test_train_rejects_an_unknown_completion_before_any_work(db):
    fail("train", "--completion", "judge", "--db", db, words=("--completion", "paper, task"))
    assert not db.exists()


def test_reproduce_takes_one_mode(db):
    fail("reproduce", "--quick", "--paper", "--db", db, words=("--quick", "--paper"))
    assert not db.exists()


@pytest.mark.parametrize("seeds, words", [("0", ("--sac-seeds", "validation seeds [0, 2]")),
                                          ("1,1", ("--sac-seeds", "distinct")),
                                          ("one", ("--sac-seeds", "'one'"))])
def test_reproduce_refuses_sac_seeds_before_it_starts(db, seeds, words):
    """A training seed of the judged trials, a repeated one or no integer: an error naming the
    option, and nothing run."""
    fail("reproduce", "--paper", "--sac-seeds", seeds, "--db", db, words=words)
    assert not db.exists()


def _free_space_dmp(db: Path) -> int:
    """A 20-basis DMP of a 1 s free-space move from the peg's start pose, stored in ``db``:
    trials of a fraction of a second (as in test_run_conditions)."""
    from contact_skills.dmp import ContactDMP
    from contact_skills.tasks import peg_in_hole as P

    t = np.arange(1001) * 1e-3
    p0, q0 = P.PegInHole().start_pose()
    p = np.tile(p0, (len(t), 1))
    p[:, 0] += 0.01 * t
    demo = Demonstration(t, p, np.tile(q0, (len(t), 1)), np.zeros((len(t), 6)), task=P.NAME)
    with Store(db) as s:
        return s.add_dmp(ContactDMP.fit(demo, 20), s.add_demonstration(demo))


def test_ctrl_c_during_a_simulated_execute_says_what_was_stored(db, monkeypatch):
    """Ctrl-C after the second of five trials: one line with the episodes kept, exit 130 (not
    typer's silent 130), and those episodes are in the store."""
    import contact_skills.runtime as runtime

    dmp_id = _free_space_dmp(db)
    real = runtime.run_trials

    def interrupted_after_two(*args, on_result, **kw):
        done = []

        def on(r):
            on_result(r)
            done.append(r)
            if len(done) == 2:
                raise KeyboardInterrupt

        return real(*args, on_result=on, **kw)

    monkeypatch.setattr(runtime, "run_trials", interrupted_after_two)
    result = run("execute", "--dmp", dmp_id, "--stiffness", "600,13", "--trials", "5",
                 "--workers", "1", "--db", db, ok=False)
    assert result.exit_code == 130 and result.stdout == ""
    assert result.stderr == f"error: interrupted (Ctrl-C): 2 of 5 episode(s) stored in {db}\n"
    assert counts(db)["episodes"] == 2


@pytest.mark.parametrize("command, target, words", [
    (["reproduce", "--quick", "--out", "OUT"], "contact_skills.experiments.reproduce",
     "the same command resumes from them"),
    (["train", "--task", "adhesive-strip", "--steps", "10"], "contact_skills.rl.train.train",
     "'contact-skills train --resume RUN' continues one"),
    (["train", "--task", "adhesive-strip", "--steps", "10", "--seeds", "1,2", "--workers", "1"],
     "contact_skills.rl.train.train_seeds", "'contact-skills train --resume RUN' continues one"),
])
def test_ctrl_c_during_a_long_simulated_command_says_how_to_go_on(db, tmp_path, monkeypatch,
                                                                 command, target, words):
    module, name = target.rsplit(".", 1)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(importlib.import_module(module), name, interrupted)
    args = [str(tmp_path / "out") if a == "OUT" else a for a in command]
    if command[0] == "train":
        args += ["--run-dir", str(tmp_path / "runs")]
    result = run(*args, "--db", db, ok=False)
    assert result.exit_code == 130 and result.stdout == ""
    assert result.stderr.startswith("error: interrupted (Ctrl-C): ") and words in result.stderr
    assert result.stderr.count("\n") == 1


@pytest.mark.parametrize("flags, peg", [(["--paper"], False), (["--paper", "--sac-peg"], True),
                                        ([], True), (["--no-sac-peg"], False),
                                        (["--quick", "--sac-peg"], True)])
def test_reproduce_s_sac_peg_flag_sets_the_peg_training(db, tmp_path, monkeypatch, flags, peg):
    """--sac-peg / --no-sac-peg override the mode's choice (full mode trains SAC on the peg,
    paper and quick mode do not); the settings reach the run."""
    import contact_skills.experiments as experiments

    seen = {}

    def capture(db_path, out, *, settings, **kw):
        seen["settings"] = settings
        return out / "report.md"

    monkeypatch.setattr(experiments, "reproduce", capture)
    run("reproduce", *flags, "--out", tmp_path / "out", "--db", db)
    assert seen["settings"].sac_peg is peg
    assert seen["settings"].paper is ("--paper" in flags)
    assert seen["settings"].concurrent_trainings == 1


def test_reproduce_s_concurrent_trainings_reach_the_run_and_must_be_positive(db, tmp_path,
                                                                            monkeypatch):
    import contact_skills.experiments as experiments

    seen = {}
    monkeypatch.setattr(experiments, "reproduce",
                        lambda db_path, out, *, settings, **kw: seen.setdefault("s", settings)
                        and out / "report.md")
    run("reproduce", "--paper", "--concurrent-trainings", "3", "--out", tmp_path / "o",
        "--db", db)
    assert seen["s"].concurrent_trainings == 3 and seen["s"].paper
    fail("reproduce", "--concurrent-trainings", "0", "--db", db,
         words=("--concurrent-trainings", "greater than or equal to 1"))
    assert not db.exists()


@pytest.mark.parametrize("overrides", [
    {"paper": True, "sac_seeds": (1, 11, 21), "concurrent_trainings": 2},
    {"quick": True}, {}, {"quick": True, "sac_peg": True}, {"sac_peg": False, "sac_seeds": (1,)}])
def test_the_report_s_regenerate_command_gives_the_run_s_settings_back(db, tmp_path, monkeypatch,
                                                                       overrides):
    """The command a report names (``reproduce_command``), run through the CLI, builds the same
    settings as the run it names, but for where and how fast it runs; settings no command line
    gives have no command."""
    from dataclasses import asdict, replace

    import contact_skills.experiments as experiments
    from contact_skills.experiments.settings import Settings, reproduce_command

    mode = {k: overrides.pop(k) for k in ("quick", "paper") if k in overrides}
    settings = Settings.of_mode(**mode, **overrides)
    command = reproduce_command(asdict(settings))
    assert command is not None and "--concurrent-trainings" not in command
    seen = {}
    monkeypatch.setattr(experiments, "reproduce",
                        lambda db_path, out, *, settings, **kw: seen.setdefault("s", settings)
                        and out / "report.md")
    run(*command.split()[1:], "--out", tmp_path / "o", "--db", db)
    assert seen["s"] == replace(settings, concurrent_trainings=1)
    assert reproduce_command(asdict(replace(settings, trials=3))) is None
