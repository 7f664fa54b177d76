"""Connecting to a real Franka from the command line, and the checks before it moves.

``--robot fr3:IP`` or ``panda:IP`` selects the backend
(:class:`~contact_skills.franka.fr3.FR3Robot`,
:class:`~contact_skills.franka.panda.PandaRobot`); ``--ft netft:IP`` a flange sensor over RDT
(its calibration read from the sensor's ``/netftapi2.xml``, or given as
``netft:IP,cpf=...,cpt=...``) and ``--ft robot`` the robot's own external-wrench estimate
(``robot,calibration=FILE``: less its pose-dependent bias, from ``contact-skills robot calibrate``;
:mod:`~contact_skills.franka.wrench_calibration`). :func:`connect` builds the backend with its
wrench source; :func:`preflight` checks a DMP against the connected robot's limits and
:func:`check_start` that the arm is at the skill's start.

The episodes themselves run on the robot's rig
(:class:`~contact_skills.runtime.franka_rig.FrankaRig`) through the one runner
(:func:`~contact_skills.runtime.trials.run_trials`), as simulated trials do.
"""

from __future__ import annotations

import importlib
import re
import urllib.request
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.franka.base import FrankaConfig, Guard, Load
from contact_skills.franka.rdt import RDT_PORT, RDTClient
from contact_skills.franka.wrench_calibration import WrenchBias, load_wrench_bias
from contact_skills.franka.wrench_source import RDTWrench, RobotWrench, WrenchSource

__all__ = ["MAX_START_DISTANCE", "ROBOTS", "RobotTarget", "SensorTarget", "check_start",
           "connect", "load_bias", "parse_calibration", "parse_ft", "parse_robot", "preflight",
           "start_distance", "workspace_guard"]

ROBOTS = {"fr3": "contact_skills.franka.fr3:FR3Robot",
          "panda": "contact_skills.franka.panda:PandaRobot"}
"""Backends by the name ``--robot`` takes."""
MAX_START_DISTANCE = 0.02
"""How far (m) the TCP may be from the demonstrated start when a run begins (unless forced):
farther, the operator has most likely not put the arm where the skill starts."""


@dataclass(frozen=True)
class RobotTarget:
    kind: str
    host: str


@dataclass(frozen=True)
class SensorTarget:
    kind: str  # "netft" or "robot"
    host: str | None = None
    port: int = RDT_PORT
    counts_per_force: float | None = None
    counts_per_torque: float | None = None
    calibration: str | None = None  # robot: the file of its estimate's bias


def parse_robot(text: str) -> RobotTarget:
    """``"fr3:IP"`` or ``"panda:IP"``."""
    kind, _, host = text.partition(":")
    if kind not in ROBOTS or not host:
        raise ValueError(f"--robot takes fr3:IP or panda:IP, got {text!r}")
    return RobotTarget(kind, host)


def parse_ft(text: str) -> SensorTarget:
    """``"robot"`` (``",calibration=FILE"``), ``"netft:IP"``, ``"netft:IP:PORT"``, optionally
    ``",cpf=N,cpt=N"``."""
    if (r := re.fullmatch(r"robot(?:,calibration=(.+))?", text)) is not None:
        return SensorTarget("robot", calibration=r.group(1))
    m = re.fullmatch(r"netft:([^:,]+)(?::(\d+))?((?:,\w+=[0-9.eE+-]+)*)", text)
    if m is None:
        raise ValueError("--ft takes robot[,calibration=FILE] or netft:IP[:PORT][,cpf=N,cpt=N], "
                         f"got {text!r}")
    extra = dict(kv.split("=") for kv in m.group(3).split(",") if kv)
    if set(extra) - {"cpf", "cpt"}:
        raise ValueError(f"unknown --ft settings {sorted(set(extra) - {'cpf', 'cpt'})}")
    cpf, cpt = extra.get("cpf"), extra.get("cpt")
    return SensorTarget("netft", m.group(1), int(m.group(2) or RDT_PORT),
                        None if cpf is None else float(cpf), None if cpt is None else float(cpt))


def parse_calibration(xml_text: str) -> tuple[float, float]:
    """``(counts per force, counts per torque)`` from a sensor's ``/netftapi2.xml``
    (``cfgcpf``, ``cfgcpt``; ATI 9620-05-C section 10.5)."""
    root = ET.fromstring(xml_text)
    try:
        return (float(root.findtext("cfgcpf")),  # type: ignore[arg-type]
                float(root.findtext("cfgcpt")))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError("the sensor's netftapi2.xml has no cfgcpf/cfgcpt") from None


def load_bias(path: str, robot: str, tcp: tuple[float, float, float]) -> WrenchBias:
    """The estimate's bias from a calibration file, if it was measured on this robot model with
    this TCP (its moments hold about that TCP only).

    Raises
    ------
    ValueError
        If the file is not a calibration, or was made with another robot or TCP.
    """
    bias = load_wrench_bias(Path(path).read_text())
    if bias.robot is not None and bias.robot != robot:
        raise ValueError(f"{path} calibrates a {bias.robot}, not a {robot}")
    if bias.tcp is None:
        raise ValueError(f"{path} does not say which TCP it was calibrated with")
    if not np.allclose(bias.tcp, tcp, atol=1e-6):
        raise ValueError(f"{path} was calibrated with the TCP at {list(bias.tcp)} m, this run's "
                         f"is at {list(tcp)}: calibrate again with this --tcp")
    return bias


def _wrench_source(ft: SensorTarget, tcp_in_sensor: tuple[float, float, float],
                   bias: WrenchBias | None) -> WrenchSource:
    if ft.kind == "robot":
        return RobotWrench(bias)
    cpf, cpt = ft.counts_per_force, ft.counts_per_torque
    if cpf is None or cpt is None:
        url = f"http://{ft.host}/netftapi2.xml"
        try:
            with urllib.request.urlopen(url, timeout=2.0) as r:
                cpf, cpt = parse_calibration(r.read().decode())
        except OSError as e:  # urllib's URLError included
            raise ValueError(
                f"cannot read the F/T sensor's calibration from {url} "
                f"({getattr(e, 'reason', e)}): check the Net F/T's address and that its web "
                f"server answers, or give the calibration instead, as --ft "
                f"netft:{ft.host},cpf=N,cpt=N (its counts per force and per torque)") from None
    client = RDTClient(ft.host, ft.port, counts_per_force=cpf, counts_per_torque=cpt)
    return RDTWrench(client, tcp_in_sensor)


def connect(robot: RobotTarget, ft: SensorTarget, *, tcp: tuple[float, float, float],
            # Load and Guard are frozen dataclasses: one shared default cannot change
            sensor_offset: float = 0.0, load: Load = Load(), guard: Guard = Guard(),  # noqa: B008
            realtime: bool = True, **config: Any):
    """The backend for ``robot`` with the wrench source for ``ft``.

    ``tcp`` is the TCP in the flange frame (axes parallel); a flange sensor's measuring frame is
    ``sensor_offset`` m along the flange's z (its tool-side face), axes parallel.
    """
    module, _, name = ROBOTS[robot.kind].partition(":")
    cls = getattr(importlib.import_module(module), name)
    bias = None if ft.calibration is None else load_bias(ft.calibration, robot.kind, tcp)
    source = _wrench_source(ft, (tcp[0], tcp[1], tcp[2] - sensor_offset), bias)
    cfg = FrankaConfig(robot.host, tcp_pos=tcp, load=load, guard=guard, realtime=realtime,
                       **config)
    return cls(cfg, source)


def workspace_guard(box: list[float] | None, max_force: float | None) -> Guard:
    """A :class:`~contact_skills.franka.base.Guard` from ``--workspace`` (six numbers, the
    lower then the upper corner) and ``--max-force``."""
    kw: dict[str, Any] = {}
    if box is not None:
        if len(box) != 6:
            raise ValueError("--workspace takes six numbers: xmin,ymin,zmin,xmax,ymax,zmax (m)")
        kw["box_min"], kw["box_max"] = tuple(box[:3]), tuple(box[3:])
    if max_force is not None:
        kw["max_force"] = float(max_force)
    return Guard(**kw)


def start_distance(dmp, p: np.ndarray) -> float:
    """How far (m) the arm's TCP is from the DMP's demonstrated start."""
    return float(np.linalg.norm(np.asarray(p) - dmp.x0))


def preflight(dmp, task, K0, robot_kind: str, *, force: bool = False,
              policy: bool = False):
    """The pre-flight check (:func:`~contact_skills.runtime.check.check_dmp`) of ``dmp`` at ``K0``
    with the limits of the robot that will run it; with ``policy`` (a policy or a training sets the
    stiffness) at every stiffness it could reach too
    (:func:`~contact_skills.runtime.check.check_stiffness_range`). A failed check is a
    ``ValueError`` unless ``force``; a reference out of the arm's reach is one always. Returns the
    first failed :class:`~contact_skills.runtime.check.CheckResult`, or the check at ``K0``."""
    from contact_skills.runtime.check import check_dmp, check_stiffness_range

    try:
        results = (check_stiffness_range(dmp, task, K0, robot=robot_kind) if policy
                   else [check_dmp(dmp, task, K0, robot=robot_kind)])
    except ValueError as e:  # the reference leaves the arm's reach: nothing to force
        raise ValueError(f"pre-flight check: {e}") from None
    verdict = next((r for r in results if not r.ok), results[0])
    if not verdict.ok and not force:
        raise ValueError(f"pre-flight check: {verdict.verdict} (run 'contact-skills check', "
                         "or --force to run anyway)")
    return verdict


def check_start(robot, dmp, *, force: bool = False) -> None:
    """A ``ValueError`` unless the TCP is within :data:`MAX_START_DISTANCE` of the DMP's
    demonstrated start (or ``force``)."""
    away = start_distance(dmp, robot.read_state().p)
    if away > MAX_START_DISTANCE and not force:
        raise ValueError(f"the TCP is {away * 1e3:.0f} mm from the demonstrated start "
                         f"{[round(float(x), 4) for x in dmp.x0]} m: put the arm there first "
                         "(or --force)")
