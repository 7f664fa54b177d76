"""``contact-skills plot``: F_ext against F_d and K^p per axis for stored episodes, overlaid and
aligned at first contact."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from recordings import recorded

from contact_skills.cli.app import app
from contact_skills.experiments import plots
from contact_skills.runtime.execution import EpisodeRecord, Outcome
from contact_skills.storage.store import Store

runner = CliRunner()


def _record(t, wrench, K=None):
    n = len(t)
    return EpisodeRecord(t=np.asarray(t, float), p=np.zeros((n, 3)),
                         q=np.tile([1.0, 0, 0, 0], (n, 1)), wrench=np.asarray(wrench, float),
                         K=np.full((n, 6), 600.0) if K is None else K, p_c=np.zeros((n, 3)),
                         q_c=np.tile([1.0, 0, 0, 0], (n, 1)), outcome=Outcome.FINISHED)


def test_first_contact_worked_example():
    """A sensor biased by (0.5, 0, -2) N: free space reads the bias (median over the first
    0.1 s, here rows 0-100), contact starts at 0.3 s and pushes F_z down by 0.5 N per 10 ms.
    Row 300: |F - F_free| = 0.5 N; row 310: 1.0 N, not above; row 320: 1.5 N > 1 N, the first
    contact. An absolute 1 N rule would have fired at row 0 on the bias alone."""
    k = np.arange(500)
    t = k * 1e-3
    w = np.zeros((len(t), 6))
    w[:, 0], w[:, 2] = 0.5, -2.0
    w[k >= 300, 2] -= 0.5 * ((k[k >= 300] - 300) // 10 + 1)  # -0.5 N at 300, -1 N at 310, ...
    assert plots.first_contact(t, w) == 320
    assert t[plots.first_contact(t, w)] == pytest.approx(0.32)
    assert plots.first_contact(t, w, threshold=0.4) == 300
    # free-space noise below the threshold does not count; a record without contact gives None
    rng = np.random.default_rng(0)
    assert plots.first_contact(t, rng.normal(0, 0.1, (len(t), 6))) is None
    assert plots.first_contact([], np.zeros((0, 6))) is None
    # compact rows (every 50th, then every one around the contact) find the same time
    rows = np.union1d(np.arange(0, len(t), 50), np.arange(220, 421))
    assert t[rows][plots.first_contact(t[rows], w[rows])] == pytest.approx(0.32)


def test_episode_figure_aligns_at_first_contact(tmp_path):
    t = np.arange(0, 1.0, 1e-3)
    recs = {}
    for label, tc in (("early", 0.2), ("late", 0.45), ("never", None)):
        w = np.zeros((len(t), 6))
        if tc is not None:
            w[t >= tc, 2] = -5.0
        recs[label] = (_record(t, w), np.tile([0, 0, -5.0, 0, 0, 0], (len(t), 1)))
    fig = plots.episode_figure(recs)
    axs = fig.axes
    assert [a.get_title() for a in axs] == ["$F_x$", "$F_y$", "$F_z$",
                                            "$K^p_x$", "$K^p_y$", "$K^p_z$"]
    assert axs[0].get_ylabel() == "force [N]" and axs[3].get_ylabel() == "$K^p$ [N/m]"
    assert axs[3].get_xlabel() == "time since first contact [s]"
    # per force axis F_ext and F_d of 3 episodes, per stiffness axis K^p; one contact line at 0
    assert [len(a.lines) for a in axs] == [3 * 2 + 1] * 3 + [3 + 1] * 3
    fz = axs[2].lines
    assert fz[0].get_xdata()[200] == pytest.approx(0.0)  # early: shifted by 0.2 s
    assert fz[2].get_xdata()[450] == pytest.approx(0.0)  # late: by 0.45 s
    assert fz[4].get_xdata()[0] == pytest.approx(0.0)  # never: unshifted
    legend = [x.get_text() for x in fig.legends[0].get_texts()]
    assert legend[:3] == ["early", "late", "never (no contact: not shifted)"]
    assert fig.axes[-1].lines[-1].get_xdata()[0] == 0.0  # the contact line
    # one episode: its own time, its contact marked where it is
    single = plots.episode_figure({"early": recs["early"]})
    assert single.axes[3].get_xlabel() == "time [s]"
    assert [len(a.lines) for a in single.axes] == [3] * 3 + [2] * 3
    assert single.axes[0].lines[-1].get_xdata()[0] == pytest.approx(0.2)
    path = plots.plot_episodes(recs, tmp_path / "e.png")
    assert path.read_bytes()[:4] == b"\x89PNG"


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A store with two real compact peg-in-hole episodes (a 100-basis DMP, fixed stiffness)."""
    from contact_skills.dmp import ContactDMP
    from contact_skills.runtime import FixedStiffness, get_task, run_trials
    from contact_skills.storage.persistence import save

    db = tmp_path_factory.mktemp("plot") / "cs.db"
    task, demo = get_task("peg-in-hole"), recorded("peg-in-hole")
    dmp, K = ContactDMP.fit(demo, 100), (600.0,) * 3 + (13.0,) * 3
    with Store(db) as s:
        dmp_id = s.add_dmp(dmp, s.add_demonstration(demo))
        results = run_trials(task, dmp, FixedStiffness(K), [0, 1], seed=0, dmp_id=dmp_id,
                             condition="fixed")
        ids = [save(s, r) for r in results]
    return db, ids, results


def _run(*args, ok=True):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.stderr
    assert (result.exit_code == 0) == ok, result.stderr
    return result


def test_plot_command_writes_the_png(stored, tmp_path, monkeypatch):
    db, (a, b), results = stored
    monkeypatch.chdir(tmp_path)
    out = _run("plot", "--episode", a, "--db", db)
    assert out.stdout == f"episode-{a}.png\n" and (tmp_path / f"episode-{a}.png").exists()
    got = json.loads(_run("plot", "--episode", a, "--episode", b, "--out", "both.png",
                          "--db", db, "--json").stdout)
    assert got["path"] == "both.png" and got["aligned"] is True
    assert (tmp_path / "both.png").read_bytes()[:4] == b"\x89PNG"
    for e, r in zip(got["episodes"], results, strict=True):
        full = plots.first_contact(r.record.t, r.record.wrench)  # of the full 1 kHz record
        assert e["first_contact"] == pytest.approx(r.record.t[full], abs=1e-6)
        assert e["samples"] < len(r.record)  # compact: the stored cycles
    assert json.loads(_run("plot", "--episodes", f"{a},{b}", "--db", db,
                           "--json").stdout)["path"] == f"episode-{a}-{b}.png"


def test_plot_figure_of_a_stored_episode(stored):
    """The command's figure from a real episode: F_d is the DMP's reference at the stored
    cycles, K^p the fixed stiffness."""
    from contact_skills.storage.persistence import record_with_reference

    db, (a, _), results = stored
    with Store(db) as s:
        record, F_d = record_with_reference(s, a)
        dmp = s.get_dmp(record.meta["dmp_id"])
    assert F_d.shape == record.wrench.shape
    ref = dmp.rollout(dt=1e-3).wrenches
    np.testing.assert_array_equal(F_d, ref[record.meta["cycles"]])
    fig = plots.episode_figure({"a": (record, F_d)})
    assert [len(ax.lines) for ax in fig.axes] == [3] * 3 + [2] * 3
    np.testing.assert_allclose(fig.axes[3].lines[0].get_ydata(), 600.0)


def test_plot_errors_are_one_line(stored, tmp_path):
    db, (a, _), _ = stored
    for args, words in ((("--episode", 99), "no episode with id 99"),
                        ((), "--episode"),
                        (("--episode", a, "--episodes", str(a)), "given twice"),
                        (("--episodes", "3,x"), "comma-separated")):
        err = _run("plot", *args, "--db", db, "--out", tmp_path / "x.png", ok=False).stderr
        assert err.startswith("error: ") and err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "x.png").exists()
    err = _run("plot", "--episode", 1, "--db", tmp_path / "none.db", ok=False).stderr
    assert err.startswith("error: ") and not (tmp_path / "none.db").exists()
