"""``reproduce``'s videos of Table I's trials (issue 30, item 2): which episodes of a cell are
rendered, the files and the report's Videos subsection, resuming, and the one-line note where no
video can be rendered.

The tests that render skip, saying why, only where no headless OpenGL library can be loaded."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest

from recordings import recorded

from contact_skills.experiments import trial_videos, video
from contact_skills.experiments.html_report import write_html
from contact_skills.experiments.report import videos_section
from contact_skills.storage.store import Store

SECONDS = 3.0  # the peg demonstration's first 3 s: a short approach, enough to render
SIZE, FPS = (96, 64), 5.0


def _gl() -> None:
    try:
        video.gl_context(64, 64).free()
    except video.NoOpenGL as e:
        pytest.skip(f"no headless OpenGL on this machine: {e}")


def _results(peg=(), strip=(), sac=()) -> dict:
    """A results dictionary with just what Table I reads."""
    return {"peg": list(peg), "strip": list(strip), "sac": {"evaluations": list(sac)}}


def _strip_row(method, offset, ids, ok):
    return {"method": method, "offset_y": offset, "episode_ids": ids, "trial_successes": ok}


def test_the_first_success_and_the_first_failure_of_each_cell():
    results = _results(
        peg=[{"n_basis": 100, "episode_ids": [5, 6, 7, 8], "trial_successes": [False, True,
                                                                              False, True]},
             {"n_basis": 1_000, "episode_ids": [9, 10], "trial_successes": [True, True]},
             {"n_basis": 10_000, "episode_ids": [], "trial_successes": []}],
        strip=[_strip_row("low", 0.0, [20, 21], [False, False]),
               _strip_row("high", 0.001, [30, 31, 32], [True, False, False])],
        sac=[_strip_row("SAC", 0.001, [40, 41], [False, True])])
    got = {c["cell"]: c for c in trial_videos.choose(results)}
    # cells that did not run (no episodes) are left out
    assert list(got) == ["peg-100-basis", "peg-1000-basis", "strip-low-original",
                         "strip-high-1mm", "strip-sac-1mm"]
    assert got["peg-100-basis"]["success"] == {"episode_id": 6, "index": 1}
    assert got["peg-100-basis"]["failure"] == {"episode_id": 5, "index": 0}
    assert got["peg-1000-basis"]["success"]["episode_id"] == 9
    assert got["peg-1000-basis"]["failure"] is None  # only successes: no failure to show
    assert got["strip-low-original"]["success"] is None
    assert got["strip-low-original"]["failure"]["episode_id"] == 20
    assert (got["strip-high-1mm"]["success"]["episode_id"],
            got["strip-high-1mm"]["failure"]["episode_id"]) == (30, 31)
    assert (got["strip-sac-1mm"]["success"]["episode_id"],
            got["strip-sac-1mm"]["failure"]["episode_id"]) == (41, 40)
    assert got["peg-100-basis"]["n"] == 4 and "1,000 basis" in got["peg-1000-basis"]["label"]


@pytest.fixture(scope="module")
def two_episodes(tmp_path_factory):
    """A store with two short simulated peg-in-hole trials at fixed stiffness, and a results
    dictionary whose 100-basis cell of Table I holds them, the first flagged a failure and the
    second a success (the step renders what the flags pick; what the trials did does not
    matter to it)."""
    from contact_skills.dmp import ContactDMP
    from contact_skills.runtime import get_task, run_trials
    from contact_skills.runtime.stiffness import FixedStiffness
    from contact_skills.storage.persistence import save

    task, demo = get_task("peg-in-hole"), recorded("peg-in-hole")
    keep = demo.t < SECONDS
    demo = replace(demo, t=demo.t[keep], positions=demo.positions[keep],
                   quaternions=demo.quaternions[keep], wrenches=demo.wrenches[keep])
    dmp = ContactDMP.fit(demo, 30)
    db = tmp_path_factory.mktemp("trial-videos") / "cs.db"
    with Store(db) as s:
        dmp_id = s.add_dmp(dmp, s.add_demonstration(demo))
        runs = run_trials(task, dmp, FixedStiffness((600.0,) * 3 + (13.0,) * 3), [0, 1],
                          seed=0, dmp_id=dmp_id, condition="fixed")
        ids = [save(s, r) for r in runs]
    peg = {"n_basis": 100, "episode_ids": ids, "trial_successes": [False, True]}
    return db, ids, _results(peg=[peg])


def _step(db, results, out, **kw):
    with Store(db) as s:
        return trial_videos.render_trial_videos(s, results, out, fps=FPS, size=SIZE, **kw)


def test_the_step_renders_links_and_resumes(two_episodes, tmp_path):
    """Both videos are written under their episode's id, the Videos subsection links them (and
    report.html shows each once, as a video); a second call renders nothing and removes a video
    of the same cell and outcome for another episode."""
    _gl()
    db, (first, second), results = two_episodes
    out = tmp_path / "run"
    got = _step(db, results, out)
    success = out / f"videos/peg-100-basis-success-episode-{second}.mp4"
    failure = out / f"videos/peg-100-basis-failure-episode-{first}.mp4"
    assert got["skipped"] is None and (got["rendered"], got["reused"]) == (2, 0)
    assert success.stat().st_size > 1000 and failure.stat().st_size > 1000
    section = videos_section({"videos": got})
    assert f"[episode {second}, success](videos/peg-100-basis-success-episode-{second}.mp4)" \
        in section
    assert f"[episode {first}, failure](videos/peg-100-basis-failure-episode-{first}.mp4)" \
        in section
    assert "first success and the first failure" in section and "96x64" in section
    (out / "report.md").write_text("# A run\n\n### Videos\n\n" + section + "\n")
    page = write_html(out).read_text()
    assert page.count("<video") == 2 and ".mp4</a>" not in page
    assert page.count(success.name) == 2  # the video's src and its fallback text, once
    stale = out / "videos/peg-100-basis-success-episode-999.mp4"
    stale.write_bytes(b"old")
    mtime = success.stat().st_mtime_ns
    again = _step(db, results, out)
    assert (again["rendered"], again["reused"]) == (0, 2) and not stale.exists()
    assert success.stat().st_mtime_ns == mtime


def test_a_video_that_cannot_be_rendered_is_left_out(two_episodes, tmp_path, monkeypatch):
    """An episode whose re-run fails is not rendered, says why, and the others still are."""
    from contact_skills.storage.persistence import RegenerationError

    db, (first, second), results = two_episodes
    monkeypatch.setattr(trial_videos, "unavailable", lambda: None)

    def render(store, episode_id, out, **kw):
        if episode_id == first:
            raise RegenerationError(f"episode {episode_id} re-ran differently")
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_bytes(b"x" * 2000)

    monkeypatch.setattr(video, "render_episode", render)
    got = _step(db, results, tmp_path)
    assert got["rendered"] == 1
    section = videos_section({"videos": got})
    assert f"episode {first}, failure, not rendered: episode {first} re-ran differently" \
        in section
    assert f"](videos/peg-100-basis-success-episode-{second}.mp4)" in section


@pytest.mark.parametrize("missing", ["imageio", "opengl"])
def test_without_imageio_or_opengl_one_line_instead(two_episodes, tmp_path, monkeypatch,
                                                    missing):
    db, _, results = two_episodes
    if missing == "imageio":
        monkeypatch.setitem(sys.modules, "imageio", None)  # import imageio fails
        monkeypatch.setitem(sys.modules, "imageio.v2", None)
        words = 'pip install -e ".[video]"'
    else:
        monkeypatch.setattr(video, "_loads", lambda names: False)
        monkeypatch.delenv("MUJOCO_GL", raising=False)
        words = "libegl1 libegl-mesa0"
    got = _step(db, results, tmp_path)
    assert got["rendered"] == 0 and words in got["skipped"] and "\n" not in got["skipped"]
    assert not list(tmp_path.rglob("*.mp4"))
    section = videos_section({"videos": got})
    note = [line for line in section.splitlines() if "No video could be rendered here" in line]
    assert len(note) == 1 and words in note[0] and "](" not in section
