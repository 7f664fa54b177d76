"""``contact-skills video``: a stored simulated episode re-run (verified against its stored hash)
and rendered by MuJoCo offscreen, with the force's arrow and the F/K^p timeline.

The tests that render skip, saying why, only where no headless OpenGL library can be loaded;
the refusals (a real robot's episode, the missing extra, no OpenGL) run everywhere."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from recordings import stored_schedule_episode

from contact_skills.cli.app import app
from contact_skills.experiments import video
from contact_skills.storage.store import Store

runner = CliRunner()

SECONDS = 7.0  # the peg demonstration's first 7 s: first contact at about 5.8 s, then pushing
FPS, WIDTH, HEIGHT = 10, 160, 128


def _gl() -> None:
    """Skip unless a headless OpenGL context can be made here."""
    try:
        video.gl_context(64, 64).free()
    except video.NoOpenGL as e:
        pytest.skip(f"no headless OpenGL on this machine: {e}")


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A store with a short simulated peg-in-hole episode under a threshold schedule that asks
    every 7 cycles (so the video's frames, every 100 cycles, fall between its requests), and
    the same episode as if it had run on a real robot."""
    got = stored_schedule_episode(tmp_path_factory.mktemp("video") / "cs.db", SECONDS, 7)
    return got["db"], got["episode"], got["real"], got["result"]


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


def test_video_of_a_stored_episode(stored, tmp_path):
    """The mp4 reads back with duration x fps frames (+1: frame 0 is the start) at the given
    size; the frames are not blank, the timeline's cursor moves, and the re-run under the
    schedule, in chunks at every frame, matched the stored hash."""
    import imageio.v2 as imageio

    _gl()
    db, episode, _, r = stored
    out = tmp_path / "trial.mp4"
    got = json.loads(_run("video", "--episode", episode, "--out", out, "--fps", FPS, "--size",
                          f"{WIDTH}x{HEIGHT}", "--db", db, "--json").stdout)
    n = len(r.record)
    assert got["verified"] == "the stored hash" and got["cycles"] == n
    assert got["frames"] == pytest.approx(n * 1e-3 * FPS, abs=1)
    assert got["newtons_per_metre"] > 0 and len(got["camera_target"]) == 3
    reader = imageio.get_reader(out)
    fps = reader.get_meta_data()["fps"]
    frames = [f for f in reader]
    reader.close()
    assert len(frames) == got["frames"] and fps == FPS
    assert all(f.shape == (HEIGHT, WIDTH, 3) for f in frames)
    strip = max(32, 2 * round(HEIGHT * video.TIMELINE_SHARE / 2))
    scene = [f[:HEIGHT - strip] for f in frames]
    assert all(s.std() > 5 for s in scene)  # not a uniform image
    timeline_first, timeline_last = frames[0][HEIGHT - strip:], frames[-1][HEIGHT - strip:]
    assert np.abs(timeline_first.astype(int) - timeline_last.astype(int)).max() > 100
    assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_the_arrow_is_drawn_as_long_as_stated(stored):
    """The force's arrow at its stated N per metre: MuJoCo's renderer draws it as far as a
    capsule between the TCP and the force's end (:data:`video.ARROW_DRAWN`), in the arrow's
    colour, where the scene without it has none."""
    import mujoco

    from contact_skills.runtime.sim_rig import SimRig
    from contact_skills.storage.persistence import load_record, stored_spec

    _gl()
    db, episode, _, _ = stored
    with Store(db) as s:
        spec = stored_spec(s, s.get_episode(episode, with_arrays=False))
        record = load_record(s, episode)
    rig = SimRig()
    rig.begin(spec)
    robot = rig.trial.robot
    model, data = robot.model, robot.data
    view = video._Offscreen(model, 320, 240)
    camera = video.contact_camera(model, data, record).camera()
    force = np.array([0.0, 0.0, 0.0, 0, 0, 0])
    # along the TCP's x axis, seen from the side: 10 N at 200 N/m is 5 cm
    force[:3] = data.site("tcp").xmat.reshape(3, 3).T @ np.array([10.0, 0.0, 0.0])
    end = data.site("tcp").xpos + np.array([0.05, 0.0, 0.0])

    def columns(draw):
        image = view.render(data, camera, lambda s: (hide(s), draw(s)))
        lit = np.argwhere(image.max(axis=2) > 40)
        return (lit[:, 1].min(), lit[:, 1].max()) if len(lit) else None

    def hide(scene):  # the whole scene: geoms, sites, anything drawn
        for i in range(scene.ngeom):
            scene.geoms[i].rgba[3] = 0.0

    def capsule(scene):
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                            np.eye(3).ravel(), np.ones(4, np.float32))
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.001, data.site("tcp").xpos, end)
        scene.ngeom += 1

    try:
        assert columns(lambda s: None) is None
        arrow = columns(lambda s: video.force_arrow(s, data, force, 200.0, 0.002))
        line = columns(capsule)
    finally:
        view.close()
    assert arrow is not None and line is not None
    assert abs(arrow[0] - line[0]) <= 3 and abs(arrow[1] - line[1]) <= 3, (arrow, line)


def test_a_real_robot_episode_has_no_video(stored, tmp_path):
    db, _, real, _ = stored
    out = tmp_path / "real.mp4"
    _one_line_error(_run("video", "--episode", real, "--out", out, "--db", db, ok=False),
                    "fr3-lab-2", "not in simulation")
    assert not out.exists()


def test_without_the_extra_the_command_names_it(stored, tmp_path, monkeypatch):
    db, episode, _, _ = stored
    monkeypatch.setitem(sys.modules, "imageio", None)  # import imageio fails
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    out = tmp_path / "x.mp4"
    _one_line_error(_run("video", "--episode", episode, "--out", out, "--db", db, ok=False),
                    'pip install -e ".[video]"')
    assert not out.exists()


def test_without_opengl_the_command_names_the_packages(stored, tmp_path, monkeypatch):
    db, episode, _, _ = stored
    monkeypatch.setattr(video, "_loads", lambda names: False)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    out = tmp_path / "x.mp4"
    _one_line_error(_run("video", "--episode", episode, "--out", out, "--db", db, ok=False),
                    "no OpenGL library", "libegl1 libegl-mesa0", "libosmesa6")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_bad_arguments_are_one_line(stored, tmp_path):
    db, episode, _, _ = stored
    for args, words in ((("--size", "160"), "WIDTHxHEIGHT"),
                        (("--size", "161x128"), "even"),
                        (("--fps", "0"), "--fps")):
        _one_line_error(_run("video", "--episode", episode, "--out", tmp_path / "x.mp4",
                             *args, "--db", db, ok=False), words)
    _one_line_error(_run("video", "--episode", 99, "--out", tmp_path / "x.mp4", "--db", db,
                         ok=False), "no episode with id 99")
    assert not list(tmp_path.iterdir())
