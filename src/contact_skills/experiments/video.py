"""A video of a stored simulated episode: its trial re-run and rendered by MuJoCo offscreen.

:func:`render_episode` rebuilds the episode's spec from the store
(:func:`~contact_skills.storage.persistence.stored_spec`), begins it on a
:class:`~contact_skills.runtime.sim_rig.SimRig` and runs it in chunks that end at every frame
and at every stiffness request, keeping exactly the request schedule of
:meth:`~contact_skills.runtime.execution.Execution.run_with` (:func:`run_in_frames`), so the
video shows the stored trial: at the end the re-run's record must hash to the stored
``record_hash``, else nothing is written (:class:`~contact_skills.storage.persistence.
RegenerationError`). Rendering only reads MuJoCo's ``mjData``; the only change to the model is
the size of its offscreen framebuffer (``vis.global_``), which the physics never reads.

What a frame shows
------------------
- **The camera** (:func:`contact_camera`) is fixed on the contact: it looks at the TCP's
  position at the episode's first contact (:func:`~contact_skills.experiments.plots.
  first_contact` on the stored record, which keeps every cycle around it), or at its last
  position if the episode never touched anything. Its distance is the smallest at which a
  sphere round that point holding the task's fixture (every geom outside the arm, as the task
  built it) and the TCP's whole path fits the view's height (MuJoCo's ``fovy``). It looks across
  the line from the robot's base to the contact (a side view, so the arm does not hide the
  tool) and :data:`ELEVATION` degrees down onto the fixture's top face, where both tasks make
  contact.
- **The force** (:func:`force_arrow`): the measured wrench's force ``F_ext`` (the sensor's
  signal as the loop reads it, TCP frame, rotated into the world) as an arrow from the TCP, at a
  scale chosen per episode so that the largest force of the stored record is as long as
  :data:`ARROW_REACH` of the framed radius, rounded up to a 1-2-5 step (reported in N per metre
  and written in the frame).
- **The timeline** (:class:`Timeline`) under the scene: ``|F_ext|`` (N) and ``K^p`` per axis
  (N/m) over the episode, from the stored record, with a cursor at the frame's time. It takes
  :data:`TIMELINE_SHARE` of the frame's height.

Headless OpenGL: EGL (Debian's ``libegl1`` and ``libegl-mesa0``) or OSMesa (``libosmesa6``,
with ``MUJOCO_GL=osmesa``), :func:`gl_context`; without either, :class:`NoOpenGL` says which
packages to install. The file is written through imageio's FFMPEG writer (imageio-ffmpeg ships
the ffmpeg binary), the optional ``video`` extra; without it, a
:class:`~contact_skills.core.extras.MissingExtra` names it.
"""

from __future__ import annotations

import ctypes
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.extras import MissingExtra

if TYPE_CHECKING:
    from contact_skills.runtime.execution import EpisodeRecord, Execution
    from contact_skills.runtime.stiffness import StiffnessSource
    from contact_skills.storage.store import Store

__all__ = ["ARROW_REACH", "ELEVATION", "GL_HINT", "INSTALL_HINT", "TIMELINE_SHARE", "NoOpenGL",
           "Timeline", "VideoResult", "contact_camera", "force_arrow", "gl_context",
           "import_imageio", "render_episode", "run_in_frames"]

INSTALL_HINT = 'pip install -e ".[video]"'
GL_HINT = ("install Debian's libegl1 libegl-mesa0 (apt-get install libegl1 libegl-mesa0), or "
           "libosmesa6 and set MUJOCO_GL=osmesa")

ELEVATION = -20.0
"""Degrees below the horizontal the camera looks: enough to see the fixture's top face (the
hole, the strip's channel) and still the tool's approach along the vertical."""
ARROW_REACH = 0.5
"""The largest force's arrow is this fraction of the framed radius: long enough to read, short
enough to stay in the frame wherever it points."""
ARROW_RGBA = (0.1, 0.9, 1.0, 1.0)
"""The arrow's colour: cyan, apart from the peg's orange, the strip's colours and the red
cursor."""
SEE_THROUGH = 0.3
"""The opacity of the tool and the fixture, through which the force's arrow shows."""
TIMELINE_SHARE = 0.25
ARROW_DRAWN = 0.5
"""The share of an ``mjGEOM_ARROW``'s length (``size[2]``, as ``mjv_connector`` sets it) that
MuJoCo's renderer draws (measured: 4.2 draws an arrow from ``from`` to ``to`` half as long as a
capsule between the same points; ``tests/test_video.py`` checks it, so that the stated N per
metre stays true)."""
"""The timeline strip's share of the frame's height."""

# the shared libraries each headless backend loads (PyOpenGL's names on Debian)
_LIBRARIES = {"egl": ("libEGL.so.1", "libEGL.so"),
              "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")}


class NoOpenGL(RuntimeError):
    """No OpenGL library for headless rendering could be loaded; the message names the Debian
    packages that provide one."""


def import_imageio():
    """``imageio.v2``, or :class:`MissingExtra` naming the ``video`` extra."""
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the writer's ffmpeg binary)
    except ImportError as e:
        raise MissingExtra(f"writing a video needs imageio and imageio-ffmpeg, which are not "
                           f"installed ({e}); install the extra: {INSTALL_HINT}") from None
    return imageio


def _loads(names: tuple[str, ...]) -> bool:
    for name in names:
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def gl_context(width: int, height: int):
    """A current headless OpenGL context of at least ``width`` x ``height``: MuJoCo's EGL one,
    or its OSMesa one when ``MUJOCO_GL=osmesa`` (or when EGL's library is missing and OpenGL
    has not been loaded for another platform yet). :class:`NoOpenGL` if neither loads."""
    asked = os.environ.get("MUJOCO_GL", "").lower().strip()
    backends = [asked] if asked in _LIBRARIES else list(_LIBRARIES)
    found = [b for b in backends if _loads(_LIBRARIES[b])]
    if not found:
        raise NoOpenGL(f"no OpenGL library for headless rendering could be loaded "
                       f"({' nor '.join(b.upper() for b in backends)}): {GL_HINT}")
    backend = found[0]
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.osmesa import GLContext
        context = GLContext(width, height)
        context.make_current()
    except Exception as e:  # a library without a driver (libEGL without Mesa's), a platform clash
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise NoOpenGL(f"OpenGL ({backend.upper()}) could not make a headless context "
                       f"({first}): {GL_HINT}") from None
    return context


class _Offscreen:
    """MuJoCo's offscreen rendering of a model into RGB arrays (what ``mujoco.Renderer`` does,
    on the context :func:`gl_context` chose, whatever ``MUJOCO_GL`` was when MuJoCo was first
    imported)."""

    def __init__(self, model, width: int, height: int, max_geom: int = 10_000) -> None:
        import mujoco

        self.mujoco = mujoco
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self.context = gl_context(width, height)
        self.model, self.width, self.height = model, width, height
        self.scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self.option, self.perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
        self.mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self.mjr)
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)

    def render(self, data, camera, decorate: Callable[[Any], None],
               text: str = "") -> NDArray[np.uint8]:
        """The scene of ``data`` from ``camera``, ``decorate(scene)`` changing and adding
        geoms, ``text`` at the top left; a new (height, width, 3) array."""
        mj = self.mujoco
        mj.mjv_updateScene(self.model, data, self.option, self.perturb, camera,
                           mj.mjtCatBit.mjCAT_ALL.value, self.scene)
        decorate(self.scene)
        mj.mjr_render(self.rect, self.scene, self.mjr)
        if text:
            mj.mjr_overlay(mj.mjtFont.mjFONT_NORMAL, mj.mjtGridPos.mjGRID_TOPLEFT, self.rect,
                           text, "", self.mjr)
        mj.mjr_readPixels(self._rgb, None, self.rect, self.mjr)
        return np.flipud(self._rgb).copy()

    def close(self) -> None:
        self.mjr.free()
        self.context.free()


# --- what a frame shows ------------------------------------------------------------------------


@dataclass(frozen=True)
class Framing:
    """Where the camera looks (world frame) and how far it frames round that point."""

    target: NDArray[np.float64]
    radius: float
    distance: float
    azimuth: float
    elevation: float

    def camera(self):
        import mujoco

        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.target
        cam.distance, cam.azimuth, cam.elevation = self.distance, self.azimuth, self.elevation
        return cam


def _base_to_world(model, data):
    """The rotation and position of the robot's base frame O (body ``link0``) in the world."""
    b = model.body("link0").id
    return data.xmat[b].reshape(3, 3).copy(), data.xpos[b].copy()


def contact_camera(model, data, record: EpisodeRecord) -> Framing:
    """The fixed camera on the episode's contact (module docstring), from the stored ``record``
    (base frame) and the scene at the trial's start."""
    from contact_skills.experiments.plots import first_contact

    R, o = _base_to_world(model, data)
    path = np.asarray(record.p) @ R.T + o
    k = first_contact(record.t, record.wrench)
    target = path[-1 if k is None else k]
    arm = model.body_rootid[model.body("link0").id]
    fixture = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0
               and model.body_rootid[model.geom_bodyid[g]] != arm]
    reach = [np.linalg.norm(data.geom_xpos[g] - target) + model.geom_rbound[g] for g in fixture]
    radius = float(max([np.max(np.linalg.norm(path - target, axis=1)), *reach]))
    half_fov = math.radians(float(model.vis.global_.fovy)) / 2
    side = math.degrees(math.atan2(target[1] - o[1], target[0] - o[0])) + 90.0
    return Framing(target=target, radius=radius, distance=radius / math.sin(half_fov),
                   azimuth=side, elevation=ELEVATION)


def arrow_scale(max_force: float, radius: float) -> float:
    """N per metre of arrow: the largest force at :data:`ARROW_REACH` of ``radius``, rounded up
    to 1, 2 or 5 times a power of ten (so the frame's legend is a round number)."""
    raw = max(max_force, 1.0) / (ARROW_REACH * radius)
    step = 10.0 ** math.floor(math.log10(raw))
    return next(m * step for m in (1.0, 2.0, 5.0, 10.0) if m * step >= raw)


def see_through(model) -> frozenset[int]:
    """The geoms drawn at :data:`SEE_THROUGH` opacity: the tool (``tool`` and the bodies under
    it) and the fixture (every geom outside the arm), so that the force's arrow at the TCP, in
    the tool and in the hole, shows through them."""
    arm = model.body_rootid[model.body("link0").id]
    tool = {model.body("tool").id}
    for b in range(model.nbody):  # parents come before their children
        if model.body_parentid[b] in tool:
            tool.add(b)
    body = model.geom_bodyid
    return frozenset(g for g in range(model.ngeom) if body[g] in tool
                     or (body[g] != 0 and model.body_rootid[body[g]] != arm))


def fade(scene, geoms: frozenset[int], opacity: float = SEE_THROUGH) -> None:
    """Draw the model's ``geoms`` in ``scene`` at ``opacity``."""
    import mujoco

    alpha = np.float32(opacity)
    kind = mujoco.mjtObj.mjOBJ_GEOM
    for i in range(scene.ngeom):
        g = scene.geoms[i]
        if g.objtype == kind and g.objid in geoms:
            g.rgba[3] = alpha


def force_arrow(scene, data, wrench: ArrayLike, newtons_per_metre: float, width: float) -> None:
    """Add to ``scene`` the force of ``wrench`` (TCP frame, as measured) as an arrow from the
    TCP (site ``tcp``) in the world, ``newtons_per_metre`` long per metre, ``width`` m thick."""
    import mujoco

    site = data.site("tcp")
    force = site.xmat.reshape(3, 3) @ np.asarray(wrench, float)[:3]
    if scene.ngeom >= scene.maxgeom or not np.linalg.norm(force) > 1e-9:
        return
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3),
                        np.eye(3).ravel(), np.array(ARROW_RGBA, np.float32))
    start = site.xpos.copy()
    mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, width, start,
                         start + force / newtons_per_metre / ARROW_DRAWN)
    scene.ngeom += 1


class Timeline:
    """The strip under the scene: ``|F_ext|`` and ``K^p`` per axis over the stored record,
    drawn once with matplotlib (Agg), and a cursor drawn per frame with numpy."""

    CURSOR = np.array([220, 30, 30], dtype=np.uint8)

    def __init__(self, record: EpisodeRecord, width: int, height: int) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        t = np.asarray(record.t)
        dpi = 100.0
        fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        canvas = FigureCanvasAgg(fig)
        fig.subplots_adjust(left=0.09, right=0.90, bottom=0.26, top=0.95)
        ax = fig.add_subplot()
        size = max(4.0, min(8.0, height / 14))
        ax.plot(t, np.linalg.norm(np.asarray(record.wrench)[:, :3], axis=1), color="black",
                lw=0.8)
        ax.set_ylabel("|F| N", fontsize=size, labelpad=1)
        ax.set_xlabel("t s", fontsize=size, labelpad=0)
        ax.set_xlim(t[0], t[-1])
        ax.set_ylim(0.0, None)
        k_axis = ax.twinx()
        for i, c in enumerate(("tab:red", "tab:green", "tab:blue")):
            k_axis.plot(t, np.asarray(record.K)[:, i], color=c, lw=0.8)
        k_axis.set_ylim(0.0, 1.1 * max(float(np.max(np.asarray(record.K)[:, :3])), 1.0))
        k_axis.set_ylabel("$K^p$ N/m", fontsize=size, labelpad=1)
        for a in (ax, k_axis):
            a.tick_params(labelsize=size, length=2, pad=1)
        canvas.draw()
        self.image = np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
        # display x of t[0] and t[-1] (pixels from the left; Agg's display origin is left)
        (x0, _), (x1, _) = ax.transData.transform([[t[0], 0.0], [t[-1], 0.0]])
        self._t, self._x = (float(t[0]), float(t[-1])), (float(x0), float(x1))
        self.width = width

    def at(self, t: float) -> NDArray[np.uint8]:
        """The strip with its cursor at time ``t``."""
        out = self.image.copy()
        (t0, t1), (x0, x1) = self._t, self._x
        x = x0 if t1 <= t0 else x0 + (min(max(t, t0), t1) - t0) / (t1 - t0) * (x1 - x0)
        c = int(round(x))
        out[:, max(0, c - 1):min(self.width, c + 1)] = self.CURSOR
        return out


# --- the run -----------------------------------------------------------------------------------


def run_in_frames(ex: Execution, source: StiffnessSource, cycles_per_frame: float,
                  on_frame: Callable[[int], None]) -> None:
    """Run ``ex`` to its end under ``source`` as :meth:`Execution.run_with` does (a request
    every ``source.period`` cycles from the first, once for a source without a period), in
    chunks that also end at every frame: ``on_frame(i)`` at cycle ``round(i *
    cycles_per_frame)`` (frame 0 before the first cycle), and once more at the end if the
    episode ended between two frames. Splitting a run changes nothing the loop computes."""
    period = source.period
    next_request, frame = ex.k, 0
    on_frame(0)
    while not ex.done:
        if ex.k == next_request:
            ex.request_stiffness(source.request(ex))
            next_request = math.inf if period is None else ex.k + int(period)
        next_frame = round((frame + 1) * cycles_per_frame)
        ex.run(int(min(next_request, next_frame) - ex.k))
        if ex.k >= next_frame or ex.done:
            frame += 1
            on_frame(frame)


@dataclass(frozen=True)
class VideoResult:
    """What :func:`render_episode` wrote."""

    path: Path
    frames: int
    fps: float
    size: tuple[int, int]
    seconds: float
    cycles: int
    target: tuple[float, float, float]
    newtons_per_metre: float
    verified: str
    render_seconds: float

    def as_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "frames": self.frames, "fps": self.fps,
                "size": list(self.size), "seconds": self.seconds, "cycles": self.cycles,
                "camera_target": list(self.target), "newtons_per_metre": self.newtons_per_metre,
                "verified": self.verified, "render_seconds": self.render_seconds}


def _temporary(path: Path) -> Path:
    """A new empty file beside ``path`` with its suffix (ffmpeg picks the container by it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    from contact_skills.storage.persistence import new_file_mode

    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    os.chmod(tmp, new_file_mode())  # mkstemp's 0o600 would stay with the renamed video
    return Path(tmp)


def render_episode(store: Store, episode_id: int, out: str | Path, *, fps: float = 30.0,
                   size: tuple[int, int] = (640, 480)) -> VideoResult:
    """Re-run the stored simulated episode ``episode_id`` and write its video to ``out``
    (module docstring): ``fps`` frames per second of episode time, ``size`` (width, height)
    pixels, even, the timeline strip included. Checks the extra, the episode and OpenGL before
    the run; the file appears only once the re-run's record matched the stored hash."""
    from contact_skills.runtime.sim_rig import SimRig
    from contact_skills.storage.persistence import expected_hash, load_record, verify_rerun
    from contact_skills.storage.persistence import stored_spec as spec_of

    width, height = (int(v) for v in size)
    if width < 64 or height < 64 or width % 2 or height % 2:
        raise ValueError(f"a video's size must be even and at least 64x64 pixels, got "
                         f"{width}x{height}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    imageio = import_imageio()
    expected, against = expected_hash(store, store.get_episode(episode_id, with_arrays=False))
    stored = load_record(store, episode_id)
    spec = spec_of(store, store.get_episode(episode_id, with_arrays=False))
    rig = SimRig()
    ex = rig.begin(spec)
    trial = rig.trial
    assert trial is not None
    strip = max(32, 2 * round(height * TIMELINE_SHARE / 2))
    started = time.perf_counter()
    view = _Offscreen(trial.robot.model, width, height - strip)
    path, tmp = Path(out), _temporary(Path(out))
    try:
        frames = _write(imageio, tmp, ex, spec.source, view, stored, fps, strip,
                        f"episode {episode_id}: {spec.task.name} trial {spec.trial}")
        result = rig.end()
        verify_rerun(episode_id, result.record, expected, against, "; no video written")
        os.replace(tmp, path)
    finally:
        view.close()
        if tmp.exists():
            tmp.unlink()
    elapsed = time.perf_counter() - started
    n = len(result.record)
    return VideoResult(path=path, frames=frames.count, fps=float(fps), size=(width, height),
                       seconds=n * ex.dt, cycles=n, target=tuple(frames.framing.target.tolist()),
                       newtons_per_metre=frames.scale, verified=against, render_seconds=elapsed)


@dataclass
class _Frames:
    count: int
    framing: Framing
    scale: float


def _write(imageio, tmp: Path, ex: Execution, source: StiffnessSource, view: _Offscreen,
           stored: EpisodeRecord, fps: float, strip: int, title: str) -> _Frames:
    """Run ``ex`` in frames (:func:`run_in_frames`) and write each to ``tmp``."""
    robot = ex.robot
    model, data = robot.model, robot.data  # type: ignore[attr-defined]
    framing = contact_camera(model, data, stored)
    camera = framing.camera()
    scale = arrow_scale(float(np.max(np.linalg.norm(stored.wrench[:, :3], axis=1), initial=0.0)),
                        framing.radius)
    timeline = Timeline(stored, view.width, strip)
    width = framing.radius / 40  # thin beside the tool at any framing
    faded = see_through(model)

    def decorate(scene, wrench) -> None:
        fade(scene, faded)
        force_arrow(scene, data, wrench, scale, width)

    legend = f"arrow: F_ext, 1 cm = {scale / 100:g} N"
    writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                macro_block_size=2, ffmpeg_log_level="error")
    count = 0

    def on_frame(i: int) -> None:
        nonlocal count
        t = ex.k * ex.dt
        wrench = robot.read_state().wrench
        image = view.render(data, camera, lambda s: decorate(s, wrench),
                            f"{title}\nt = {t:.2f} s\n{legend}")
        writer.append_data(np.concatenate([image, timeline.at(t)], axis=0))
        count += 1

    try:
        run_in_frames(ex, source, 1.0 / (fps * ex.dt), on_frame)
    finally:
        writer.close()
    return _Frames(count=count, framing=framing, scale=scale)
