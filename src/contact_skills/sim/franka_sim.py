"""franka-sim as a peer for the FR3 backend: the libfranka protocol on loopback, without a robot.

``franka-sim`` (PyPI) serves the FR3's libfranka protocol from a MuJoCo model and, when asked,
enforces the FCI's limits the way the robot does (a 5 mm one-cycle jump ends the motion with
``cartesian_motion_generator_velocity_discontinuity``; ``automatic_error_recovery`` clears it).
It has no F/T sensor and no contact reflexes. It pins ``numpy 1.26`` and ``mujoco < 3.3``, which
this project's environment does not have, so it runs from a virtual environment of its own
(:func:`ensure_venv`, built once from the registry into a cache directory and reused) as a
separate process (:class:`FrankaSim`), stopped by its PID.

The model it simulates is this project's own FR3 (:func:`sim_arm_mjcf`), written to the file
``$FR3_MJCF`` names (franka-sim otherwise downloads one). franka-sim reports the pose of the body
named ``link7`` composed with ``F_T_EE`` as ``O_T_EE``, and ``F_T_EE`` starts as the identity,
as on a robot without an end effector configured, where ``O_T_EE`` is the flange. So the file
names the body at the flange ``link7`` (the body that carries joint 7, DH frame 7, is renamed):
then ``O_T_EE`` is the flange pose, as on the robot.

The server binds ``127.0.0.1`` only (its console script binds every interface) on libfranka's
fixed port 1337, so one simulator runs per machine at a time.

A simulated hand
----------------
franka-sim has no person to guide the arm. :class:`HandPush` puts one in the simulator's
process: once the simulator has compiled its model and before its physics loop starts, it
installs a MuJoCo callback that pushes the flange body
(``link7``) with a scripted force through ``mjData.xfrc_applied`` once the client runs a torque
motion (the guiding mode), so a recording test meets a hand-guided arm. The callback is
MuJoCo's *passive* one (``mujoco.set_mjcb_passive``), not the control one: franka-sim compiles
its model with actuation disabled (``mjDSBL_ACTUATION``, it drives ``qfrc_applied`` itself),
and MuJoCo then skips ``mjcb_control`` (measured on its MuJoCo 3.2.7: 0 calls in 100 steps),
while ``mjcb_passive`` runs in every ``mj_step`` of its physics loop, before the applied forces
are summed (franka-sim writes only ``qfrc_applied``, so ``xfrc_applied`` is the hand's alone).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

__all__ = [
    "FRANKA_SIM_PORT",
    "FRANKA_SIM_VERSION",
    "SIM_START_JOINTS",
    "FrankaSim",
    "HandPush",
    "cache_dir",
    "ensure_venv",
    "sim_arm_mjcf",
]

FRANKA_SIM_VERSION = "1.1.7"
"""The franka-sim release the tests were written against."""
FRANKA_SIM_PORT = 1337
"""libfranka's command port (fixed: a client cannot choose another)."""
SIM_START_JOINTS = (0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785)
"""The joints franka-sim starts the arm at (its ``ARM_INITIAL_Q``)."""

_SERVER = (
    "from franka_sim import FrankaSimServer\n"
    "server = FrankaSimServer(host='127.0.0.1', enable_gripper=False,\n"
    "                         enforce_motion_limits=True, enforce_comm_constraints=True)\n"
    "{hand}"
    "server.start()\n"
)

_HAND = """\
import json, mujoco, numpy as np
from franka_sim.control_modes import ControlMode
push = json.loads({push!r})
force = np.array(push["force"], dtype=float)
hand = {{"body": None, "t0": None}}

def ramp(x):
    x = min(max(x, 0.0), 1.0)
    return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)

def push_flange(m, d):
    if server.physics_sim.control_mode != ControlMode.TORQUE:
        hand["t0"] = None
        d.xfrc_applied[:, :3] = 0.0
        return
    if hand["body"] is None:
        hand["body"] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link7")
        if hand["body"] < 0:
            raise RuntimeError("the simulated hand finds no flange body 'link7'")
    if hand["t0"] is None:
        hand["t0"] = d.time
    t = d.time - hand["t0"] - push["delay"]
    up, hold, down = push["rise"], push["hold"], push["fall"]
    level = ramp(t / up) - ramp((t - up - hold) / down)
    d.xfrc_applied[hand["body"], :3] = level * force

# installed once the model is compiled (MuJoCo's bindings cannot call Python back on the
# compiler's own model), before the physics loop starts
compile_and_settle = server.physics_sim.initialize_simulation

def initialize_with_hand():
    compile_and_settle()
    mujoco.set_mjcb_passive(push_flange)

server.physics_sim.initialize_simulation = initialize_with_hand
"""


@dataclass(frozen=True)
class HandPush:
    """A simulated hand's push on the flange during each torque motion (module docstring).

    From ``delay`` s after the torque motion starts, the force rises smoothly (a quintic) to
    ``force`` over ``rise`` s, holds ``hold`` s and falls to zero over ``fall`` s. It acts at the
    flange body's origin (the body has no mass of its own), in the base frame.
    """

    force: tuple[float, float, float]
    """Peak force (N), base frame."""
    delay: float = 0.1
    rise: float = 0.1
    hold: float = 0.3
    fall: float = 0.1

    def __post_init__(self) -> None:
        if len(self.force) != 3 or not self.delay >= 0 or not min(self.rise, self.hold,
                                                                    self.fall) > 0:
            raise ValueError("a push needs a 3-vector force, delay >= 0 and positive times")

    @property
    def impulse(self) -> tuple[float, float, float]:
        """The push's time integral (N s): the ramps average half the peak."""
        span = self.hold + (self.rise + self.fall) / 2
        return tuple(f * span for f in self.force)  # type: ignore[return-value]

    @property
    def end(self) -> float:
        """When the push is over, from the start of the torque motion (s)."""
        return self.delay + self.rise + self.hold + self.fall


def cache_dir() -> Path:
    """Where built environments are kept: ``$CONTACT_SKILLS_CACHE``, else
    ``$XDG_CACHE_HOME/contact-skills``, else ``~/.cache/contact-skills``."""
    if env := os.environ.get("CONTACT_SKILLS_CACHE"):
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "contact-skills"


def ensure_venv(root: Path | None = None, version: str = FRANKA_SIM_VERSION, *,
                timeout: float = 600.0) -> Path:
    """The Python of a virtual environment with ``franka-sim==version``, built if missing.

    Built with the running interpreter's ``venv`` and ``pip`` from the package registry into
    ``root`` (default ``cache_dir() / "franka-sim-<version>"``) and marked complete only once
    pip has succeeded; a half-built one is removed and built again. A file lock makes concurrent
    callers wait for one build.

    Raises
    ------
    RuntimeError
        If the build fails (with pip's output).
    """
    root = Path(root) if root is not None else cache_dir() / f"franka-sim-{version}"
    python = root / "bin" / "python"
    done = root / ".complete"
    root.parent.mkdir(parents=True, exist_ok=True)
    with open(root.parent / f".{root.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if done.exists():
            return python
        shutil.rmtree(root, ignore_errors=True)
        for cmd in ([sys.executable, "-m", "venv", str(root)],
                    [str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q",
                     f"franka-sim=={version}"]):
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
            if r.returncode != 0:
                raise RuntimeError(f"building franka-sim's environment failed: {' '.join(cmd)}"
                                   f"\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
        done.write_text(version)
    return python


def sim_arm_mjcf(robot: str = "fr3") -> str:
    """The MJCF of this project's arm for franka-sim (module docstring): the ``robot``'s
    published kinematics and limits from :func:`~contact_skills.sim.panda.build_panda`, no
    sensor or tool, the flange body named ``link7``."""
    from contact_skills.sim.panda import build_panda

    spec = build_panda(robot=robot, with_ft_sensor=False, name=robot)
    spec.body("link7").name = "link7_joint"
    spec.body("tool").name = "link7"  # the empty body at the flange (with_ft_sensor=False)
    # the base is welded to the world; franka-sim's MuJoCo (< 3.3) refuses a massless body with
    # gravity compensation, so it gets a nominal inertial that moves nothing
    base = spec.body("link0")
    base.explicitinertial = True
    base.mass = 1.0
    base.ipos = [0.0, 0.0, 0.05]
    base.fullinertia = [0.01, 0.01, 0.01, 0.0, 0.0, 0.0]
    return spec.to_xml()


def _port_open(port: int) -> bool:
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


class FrankaSim:
    """A franka-sim server in its own process on ``127.0.0.1:1337``.

    Parameters
    ----------
    python
        The interpreter of franka-sim's environment (:func:`ensure_venv`).
    mjcf
        The model file (:func:`sim_arm_mjcf`), passed as ``$FR3_MJCF``.
    log
        File that receives the server's output.
    startup_timeout
        Seconds to wait for the port to open.
    hand
        A simulated hand that pushes the flange during torque motions (:class:`HandPush`), or
        None.

    Use as a context manager, or :meth:`start` and :meth:`stop`.
    """

    def __init__(self, python: Path, mjcf: Path, log: Path, *,
                 startup_timeout: float = 60.0, hand: HandPush | None = None) -> None:
        self.python, self.mjcf, self.log = Path(python), Path(mjcf), Path(log)
        self.startup_timeout = float(startup_timeout)
        self.hand = hand
        self.process: subprocess.Popen | None = None

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def start(self) -> Self:
        """Start the server and wait until it accepts connections.

        Raises
        ------
        RuntimeError
            If the port is taken already, or the server exits or does not open it in time
            (with the end of its log).
        """
        if _port_open(FRANKA_SIM_PORT):
            raise RuntimeError(f"port {FRANKA_SIM_PORT} is in use on 127.0.0.1: another "
                               "franka-sim (or robot bridge) is running")
        env = {**os.environ, "FR3_MJCF": str(self.mjcf)}
        hand = "" if self.hand is None else _HAND.format(push=json.dumps(asdict(self.hand)))
        with open(self.log, "wb") as out:
            self.process = subprocess.Popen([str(self.python), "-c", _SERVER.format(hand=hand)],
                                            env=env, stdout=out, stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + self.startup_timeout
        while not _port_open(FRANKA_SIM_PORT):
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                tail = self.log.read_text(errors="replace")[-3000:]
                raise RuntimeError(f"franka-sim did not start (log {self.log}):\n{tail}")
            time.sleep(0.1)
        return self

    def stop(self) -> None:
        """Terminate the server by its PID (SIGTERM, then SIGKILL after 10 s)."""
        p, self.process = self.process, None
        if p is None or p.poll() is not None:
            return
        p.terminate()
        try:
            p.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10.0)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()
