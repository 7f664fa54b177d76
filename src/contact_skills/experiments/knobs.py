"""The declared modelling choices ("knobs") and how each is applied to a trial.

Every choice that can decide whether a condition passes is a named parameter with its source,
chosen before any success rate was looked at; :data:`KNOBS` lists the ones the report's
sensitivity section (:func:`contact_skills.experiments.sensitivity.stage_sensitivity`) sweeps
around their chosen values, and :func:`apply_knob` turns one knob value into the task and trial
options a trial runs with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
from contact_skills.runtime.trials import ERROR_IS_FAILURE

__all__ = ["KNOBS", "Knob", "apply_knob", "fit_options", "knob", "teacher_overrides"]

PEG, STRIP = "peg-in-hole", "adhesive-strip"


@dataclass(frozen=True)
class Knob:
    """A declared modelling choice the sensitivity sweep varies around its chosen value.

    Attributes
    ----------
    key
        Short name, used in condition names.
    label
        What it is, with its unit.
    where
        Where the value goes: ``"robot"`` (a keyword of the simulated robot), ``"sensor"`` (a
        keyword of its :class:`~contact_skills.sim.ft_sensor.Axia80`), ``"trial"`` (a
        keyword of :func:`~contact_skills.runtime.trials.start_trial`), ``"physics"`` (a field
        of the trial's :class:`~contact_skills.sim.physics.Physics`), ``"task"`` (a field of
        the task's parameters), ``"termination"`` (a field of the task's termination rule),
        ``"teacher"`` (a field of the teacher's arm: new demonstrations and fits) or ``"fit"``
        (the DMP fit's phase: new fits of the same demonstration, :func:`fit_options`).
    field
        The keyword or field name.
    tasks
        The tasks it applies to.
    values
        The swept values; :attr:`chosen` is among them.
    chosen
        The value every other stage uses (chosen from its source, before any success rate).
    source
        Where the chosen value comes from.
    """

    key: str
    label: str
    where: str
    field: str
    tasks: tuple[str, ...]
    values: tuple[Any, ...]
    chosen: Any
    source: str


KNOBS: tuple[Knob, ...] = (
    Knob("cutoff_frequency", "libfranka command low-pass (Hz; 1000 = off)", "robot",
         "cutoff_frequency", (PEG, STRIP), (1000.0, 100.0, 30.0), 100.0,
         "libfranka 0.9.2 kDefaultCutoffFrequency (lowpass_filter.h), franka_ros 0.8-0.9"),
    Knob("limit_rate", "libfranka Cartesian rate limiter", "robot", "limit_rate", (PEG, STRIP),
         (True, False), True, "libfranka 0.9.2 Robot::control default (robot.h)"),
    Knob("joint_elasticity", "joint springs (Nm/rad; None = rigid joints)", "robot",
         "joint_stiffness", (PEG, STRIP), (None, 7000.0, 20000.0), None,
         "rigid: no identified Panda value; 7000 = franka_description's placeholder K "
         "(robot.panda.PANDA_JOINT_STIFFNESS), 20000 = Harmonic Drive CSF sizes 20-25 (1.3-3.4e4)"),
    Knob("sensor_lowpass", "Axia80 on-board low-pass (Hz; None = no filtering)", "sensor",
         "lowpass", (PEG, STRIP), (None, 200.0, 50.0), None,
         "ATI Axia manual 9620-05-C sec. 5.4: power-on default no filtering"),
    Knob("sensor_latency", "Axia80 delivery latency (control cycles)", "sensor", "latency",
         (PEG, STRIP), (0, 1, 3), 1,
         "one cycle of UDP transfer to an unsynchronised 1 kHz loop (no manual figure)"),
    Knob("wrench_cutoff", "controller wrench low-pass (Hz; None = off)", "trial",
         "wrench_cutoff", (PEG, STRIP), (None, 100.0, 50.0, 25.0), DEFAULT_WRENCH_CUTOFF,
         "contact_skills.control.filters.DEFAULT_WRENCH_CUTOFF: off, as the paper"),
    Knob("friction", "friction range per trial (peg: PLA/PLA; strip: steel/polymer)", "task",
         "friction_range", (PEG, STRIP), ("x0.5", "x1", "x1.5"), "x1",
         "the tasks' friction_range (surface pairs' handbook ranges), scaled"),
    Knob("peg_collision", "peg: collision model of the same surfaces (24-wall hole, 48-gon peg)",
         "task", "collision", (PEG,), ("sectored", "single-mesh"), "sectored",
         "tasks.peg_in_hole: the sectored model is faster; both are the same geometry"),
    Knob("clamp_gap", "strip: gap between the run's ends and the clamps (m)", "task",
         "clamp_gap", (STRIP,), (0.0005, 0.001, 0.002), 0.001,
         "AdhesiveStripParams.clamp_gap"),
    Knob("strip_profile", "strip: the tape's cross-section (channel, flat, crown)", "task",
         "strip_profile", (STRIP,), ("channel", "flat", "crown"), "channel",
         "the paper: 'pressing a tape into a press fit along a long, curved channel' "
         "(tasks.adhesive_strip; crown: the earlier model)"),
    Knob("channel_recess", "strip: seated tape below the channel's edges (m)", "task",
         "channel_recess", (STRIP,), (0.0005, 0.001, 0.0015), 0.001,
         "AdhesiveStripParams.channel_recess (no drawing of the paper's fixture)"),
    Knob("press_fit_stages", "strip: press-fit stages (1 = constant resistance)", "task",
         "press_fit_stages", (STRIP,), (1, 2, 4), 4,
         "AdhesiveStripParams.press_fit_stages: resistance growing with the engaged depth "
         "(interference fit, F = mu p A); 1 = the earlier Coulomb model"),
    Knob("stage_timeconst", "strip: time constant of the press fit's stage ends and friction (s)",
         "task", "stage_timeconst", (STRIP,), (0.0005, 0.001, 0.002), 0.002,
         "AdhesiveStripParams.solref's 2 ms (the tape's bulk, as every contact); 0.5 ms = the "
         "earlier two time steps at 4 sub-steps (bench/convergence.py: unresolved)"),
    Knob("press_fit", "strip: press-fit force per length of tape (N/m; 400 = 0.4 N/mm)", "task",
         "press_fit_per_length", (STRIP,), (200.0, 400.0, 800.0), 400.0,
         "AdhesiveStripParams.press_fit_per_length (push-in seals: a few tens of N per 100 mm)"),
    Knob("error_is_failure", "a robot error fails the trial (False: the peg's depth alone)",
         "trial", "error_is_failure", (PEG,), (True, False), ERROR_IS_FAILURE,
         "the paper's labels success / terminated / error (runtime.trials.ERROR_IS_FAILURE)"),
    Knob("tremor", "teacher: hand tremor, 8-12 Hz (N std; the moment in proportion)", "teacher",
         "tremor_force",
         (PEG, STRIP), (0.3, 1.0, 1.5), 0.3,
         "HumanArm.tremor_force (Arch Neurol 1982;39:358: 0.24 N RMS typical, 0.85 N top)"),
    Knob("vibration", "teacher: arm and sensor-mount vibration, 12-30 Hz (N std; the moment in "
         "proportion)", "teacher", "vibration_force", (PEG, STRIP), (0.0, 0.1, 0.3), 0.1,
         "HumanArm.vibration_force (this model's elastic joints: 0.09-0.14 N RMS in contact)"),
    Knob("phase_end", "DMP: the phase's end value z(T) = exp(-alpha_z)", "fit", "alpha_z",
         (PEG, STRIP), (math.exp(-1.0), 0.1, 0.01), math.exp(-1.0),
         "the paper: alpha_z = 1 with tau = T (dmp package docstring); z(T) is not given"),
    Knob("push_times", "teacher: push onset and release times, scaled (x0: a 1 ms step)",
         "teacher", "push_times", (PEG, STRIP), ("x0", "x0.5", "x1", "x2"), "x1",
         "HumanArm.push_rise_time / push_release_time (Mathern et al. 2018)"),
    Knob("substeps", "MuJoCo steps per 1 ms control cycle (implicitfast)", "physics",
         "n_substeps", (PEG, STRIP), (4, 8, 16), 8,
         "the timestep convergence study (bench/convergence.py, "
         "docs/results/2026-12-24-timestep-convergence.md): the cheapest setting within its "
         "declared tolerance"),
    Knob("force_threshold", "strip: termination force threshold e_term,F (N)", "termination",
         "force", (STRIP,), (3.0, 7.0, 10.0, 15.0), 7.0,
         "adhesive_strip.TERMINATION (the demonstrations' own replays must pass)"),
)
"""The declared knobs of the sensitivity sweep
(:func:`~contact_skills.experiments.sensitivity.stage_sensitivity`)."""


def knob(key: str) -> Knob:
    """The knob called ``key`` (``ValueError`` listing the known ones otherwise)."""
    for k in KNOBS:
        if k.key == key:
            return k
    raise ValueError(f"unknown knob {key!r}; known: {', '.join(k.key for k in KNOBS)}")


def apply_knob(task_name: str, which: Knob, value: Any, options: dict[str, Any]):
    """``(task, options)`` for a trial of ``task_name`` with ``which`` at ``value``, the other
    trial options as given (``options`` is updated). A ``"teacher"`` or ``"fit"`` knob acts
    through the demonstration or the fit and so the DMP (:func:`teacher_overrides`,
    :func:`fit_options`), not here."""
    from contact_skills.runtime import get_task

    task = get_task(task_name)
    if which.where == "trial":
        options[which.field] = value
    elif which.where == "physics":
        from contact_skills.sim.physics import Physics

        options["physics"] = Physics(**{which.field: value})
    elif which.where == "robot":
        options["robot_options"] = {which.field: value}
    elif which.where == "sensor":
        from contact_skills.sim.ft_sensor import Axia80

        options["robot_options"] = {"ft_sensor": Axia80(**{which.field: value})}
    elif which.where == "termination":
        options["termination"] = replace(task.termination, **{which.field: value})
    elif which.where == "task":
        if which.field == "friction_range":
            scale = float(str(value).lstrip("x"))
            value = tuple(scale * f for f in task.params.friction_range)
        task = get_task(task_name, replace(task.params, **{which.field: value}))
    return task, options


def teacher_overrides(task: str, which: Knob, value: Any) -> dict[str, Any]:
    """The teacher-arm fields a ``"teacher"`` knob's value sets: ``push_times`` scales both
    times; a force knob (``tremor``, ``vibration``) sets its force and scales its moment by the
    same factor, so that 0 switches the disturbance off."""
    from contact_skills.runtime import get_task

    arm = get_task(task).teacher_arm
    if which.field.endswith("_force"):
        moment = which.field.removesuffix("_force") + "_moment"
        return {which.field: value, moment: getattr(arm, moment) * value / which.chosen}
    if which.field != "push_times":
        raise ValueError(f"unknown teacher knob field {which.field!r}")
    scale = float(str(value).lstrip("x"))
    return {"push_rise_time": scale * arm.push_rise_time,
            "push_release_time": scale * arm.push_release_time}


def fit_options(which: Knob, value: Any) -> dict[str, Any]:
    """The :meth:`~contact_skills.dmp.ContactDMP.fit` keywords a ``"fit"`` knob's value sets:
    ``phase_end`` z(T) is ``alpha_z = -ln z(T)`` (with ``tau = T``)."""
    if which.field == "alpha_z":
        return {"alpha_z": -math.log(float(value))}
    raise ValueError(f"unknown fit knob field {which.field!r}")
