"""The trial's numerical settings (robot.physics) and the convergence study's verdicts."""

from __future__ import annotations

import mujoco
import pytest

from contact_skills.experiments import convergence as C
from contact_skills.runtime import get_task
from contact_skills.runtime.trials import start_trial
from contact_skills.sim.physics import Physics


@pytest.mark.parametrize("bad, message", [
    ({"n_substeps": 0}, "n_substeps"), ({"n_substeps": 1.5}, "n_substeps"),
    ({"integrator": "leapfrog"}, "unknown integrator 'leapfrog'"),
    ({"iterations": 0}, "iterations"), ({"tolerance": -1.0}, "tolerance"),
])
def test_bad_settings_are_refused_with_the_field_named(bad, message):
    with pytest.raises(ValueError, match=message):
        Physics(**bad)


def test_a_trial_runs_at_the_settings_it_is_given():
    from contact_skills.dmp import ContactDMP
    from contact_skills.tasks.demos import make_demonstration

    task = get_task("peg-in-hole")
    dmp = ContactDMP.fit(make_demonstration(task, 0), 20)
    physics = Physics(2, "euler", iterations=7, tolerance=1e-5)
    trial = start_trial(task, dmp, task.stiffness, seed=0, trial=0, physics=physics)
    opt = trial.robot.model.opt
    assert trial.robot.n_substeps == 2 and opt.timestep == pytest.approx(5e-4)
    assert opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert (opt.iterations, opt.tolerance) == (7, pytest.approx(1e-5))
    t0 = trial.robot.data.time
    trial.execution.run(50)  # 50 cycles: 100 physics steps of 0.5 ms
    assert trial.robot.data.time - t0 == pytest.approx(0.05, abs=1e-9)
    default = start_trial(task, dmp, task.stiffness, seed=0, trial=0)
    assert default.robot.n_substeps == task.n_substeps == Physics().n_substeps


def _row(setting, trial, success=True, ending="finished", rms=0.0, peak=10.0, cycles=1000,
         cpu=1.0):
    return {"setting": setting, "task": "t", "condition": "c", "teacher": 0, "trial": trial,
            "success": success, "ending": ending, "rms_force": rms, "peak_force": peak,
            "penetration": 1e-5, "error": ending.startswith("error"), "cycles": cycles,
            "cpu_seconds": cpu}


def test_a_setting_converges_only_inside_both_tolerances_and_the_cheapest_is_chosen():
    ref = C.REFERENCE.label
    rows = [_row(ref, i, rms=None, cpu=4.0) for i in range(100)]
    # 98 of 100 outcomes agree and the median RMS is inside: converged
    rows += [_row("a", i, success=i >= 2, ending="finished" if i >= 2 else "terminated: Fz",
                  rms=0.1, cpu=1.0) for i in range(100)]
    # 97 agree: not converged, though cheaper
    rows += [_row("b", i, success=i >= 3, rms=0.1, cpu=0.5) for i in range(100)]
    # outcomes agree, median RMS 0.2 N > 0.173 N: not converged
    rows += [_row("c", i, rms=0.2, cpu=0.5) for i in range(100)]
    summary = {s["setting"]: s for s in C.summarise(rows)}
    # against another reference, the same rows have no reference rows: nothing to summarise
    assert C.summarise(rows, Physics(16)) == []
    assert summary["a"]["success_agreement"] == pytest.approx(0.98)
    assert summary["a"]["ending_agreement"] == pytest.approx(0.98)
    assert [summary[k]["converged"] for k in (ref, "a", "b", "c")] == [True, True, False, False]
    assert summary["a"]["cpu_per_sim_second"] == pytest.approx(1.0)
    assert C.choose(list(summary.values())) == "a"


def test_a_terminated_trial_is_compared_with_the_reference_over_its_contact(tmp_path):
    """The strip at its low stiffness terminates (its last cycle sends no command); its trace is
    saved by the reference and compared against by another setting."""
    import pickle

    from contact_skills.dmp import ContactDMP
    from contact_skills.tasks import adhesive_strip as A
    from contact_skills.tasks.demos import make_demonstration

    path = tmp_path / "dmp.pkl"
    path.write_bytes(pickle.dumps(ContactDMP.fit(make_demonstration(A.NAME, 0), 100)))
    rows = [C.run_job(C.Job(s, A.NAME, "low", 0, 0, str(path), ("fixed", A.LOW), str(tmp_path),
                            reference=Physics(1)))
            for s in (Physics(1), Physics(1, "euler"))]
    assert all(r["ending"].startswith("terminated: ") for r in rows)
    assert rows[0]["rms_force"] is None  # the reference itself
    assert 0.0 <= rows[1]["rms_force"] < 10.0 and rows[1]["penetration"] > 0.0


def test_the_floor_rule_accepts_what_matches_the_reference_s_own_agreement_with_a_finer_step():
    ref = {"setting": "ref", "success_agreement": 1.0, "ending_agreement": 1.0,
           "rms_force_median": 0.0, "cpu_per_sim_second": 4.0}
    summary = [ref,
               {**ref, "setting": "a", "success_agreement": 0.96, "ending_agreement": 0.95,
                "rms_force_median": 0.1, "cpu_per_sim_second": 2.0},
               {**ref, "setting": "b", "success_agreement": 0.96, "ending_agreement": 0.94,
                "rms_force_median": 0.1, "cpu_per_sim_second": 1.0},
               {**ref, "setting": "c", "success_agreement": 0.99, "ending_agreement": 0.99,
                "rms_force_median": 0.5, "cpu_per_sim_second": 0.5}]
    check = [{**ref, "setting": "finer"},
             {**ref, "success_agreement": 0.97, "ending_agreement": 0.95}]
    assert C.floor_choice(summary, check) == (pytest.approx(0.95), "a")
    # a floor above the declared tolerance asks no more than the tolerance
    check[1] = {**ref, "success_agreement": 0.99, "ending_agreement": 0.99}
    assert C.floor_choice(summary, check) == (pytest.approx(0.99), "ref")
