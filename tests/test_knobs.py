"""The declared knobs: each chosen value is the one the code runs with, and each value applies."""

from __future__ import annotations

import inspect
import math

import pytest

from contact_skills.dmp import ContactDMP
from contact_skills.experiments.knobs import KNOBS, apply_knob, fit_options, knob, teacher_overrides
from contact_skills.runtime import TerminationRule, get_task
from contact_skills.sim.ft_sensor import Axia80
from contact_skills.sim.mujoco_panda import SimulatedPanda


def _default(k) -> object:
    """What the code uses when nobody sets the knob."""
    if k.where == "robot":
        return inspect.signature(SimulatedPanda).parameters[k.field].default
    if k.where == "sensor":
        return getattr(Axia80(), k.field)
    if k.where == "trial":
        from contact_skills.runtime import start_trial

        return inspect.signature(start_trial).parameters[k.field].default
    if k.where == "fit":  # the knob's value as the fit's default alpha_z gives it
        alpha_z = inspect.signature(ContactDMP.fit).parameters["alpha_z"].default
        return math.exp(-alpha_z)
    task = get_task(k.tasks[0])
    if k.where == "physics":  # every task's own default, and the Physics default, agree
        from contact_skills.sim.physics import Physics

        assert {get_task(t).n_substeps for t in k.tasks} == {getattr(Physics(), k.field)}
        return task.n_substeps
    if k.where == "teacher" and k.field != "push_times":
        return getattr(task.teacher_arm, k.field)
    if k.where == "termination":
        return getattr(task.termination, k.field)
    if k.where == "task" and k.field != "friction_range":
        return getattr(task.params, k.field)
    return "x1"  # the scaled knobs: their chosen scale is 1


@pytest.mark.parametrize("k", KNOBS, ids=lambda k: k.key)
def test_the_chosen_value_is_what_the_code_runs_with(k):
    assert k.chosen in k.values
    assert k.chosen == _default(k)
    assert k.source and k.label


@pytest.mark.parametrize("k", [k for k in KNOBS if k.where not in ("teacher", "fit")],
                         ids=lambda k: k.key)
def test_every_value_reaches_the_trial(k):
    for task_name in k.tasks:
        for value in k.values:
            task, options = apply_knob(task_name, k, value, {"wrench_cutoff": None})
            if k.where == "trial":
                assert options[k.field] == value
            elif k.where == "robot":
                assert options["robot_options"] == {k.field: value}
            elif k.where == "physics":
                assert getattr(options["physics"], k.field) == value
            elif k.where == "sensor":
                assert getattr(options["robot_options"]["ft_sensor"], k.field) == value
            elif k.where == "termination":
                assert isinstance(options["termination"], TerminationRule)
                assert getattr(options["termination"], k.field) == value
            elif k.field == "friction_range":
                base = get_task(task_name).params.friction_range
                scale = float(value.lstrip("x"))
                assert task.params.friction_range == pytest.approx(tuple(scale * f for f in base))
            else:
                assert getattr(task.params, k.field) == value


def test_teacher_knob_scales_both_push_times_and_unknown_knobs_fail():
    k = knob("push_times")
    arm = get_task("peg-in-hole").teacher_arm
    assert teacher_overrides("peg-in-hole", k, "x2") == {
        "push_rise_time": 2 * arm.push_rise_time, "push_release_time": 2 * arm.push_release_time}
    assert teacher_overrides("peg-in-hole", k, "x0")["push_rise_time"] == 0.0
    with pytest.raises(ValueError, match="unknown knob 'nope'"):
        knob("nope")


def test_force_content_knobs_set_the_arm_and_phase_end_sets_alpha_z():
    arm = get_task("peg-in-hole").teacher_arm
    assert teacher_overrides("peg-in-hole", knob("tremor"), 1.5) == {
        "tremor_force": 1.5, "tremor_moment": pytest.approx(5 * arm.tremor_moment)}
    assert teacher_overrides("adhesive-strip", knob("vibration"), 0.0) == {
        "vibration_force": 0.0, "vibration_moment": 0.0}  # off is off, moments too
    assert fit_options(knob("phase_end"), 0.01) == {"alpha_z": pytest.approx(math.log(100))}
    assert fit_options(knob("phase_end"), knob("phase_end").chosen) == {"alpha_z": 1.0}
