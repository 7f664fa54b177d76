"""The trial runner (runtime/trials.py): per-(seed, trial) determinism, worker independence,
helpers.

The DMP is a 100-basis fit of a teacher demonstration of peg-in-hole (the simulated person
hand-guiding the simulated robot), recorded once per module (~2.5 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from contact_skills.dmp import ContactDMP, Reference
from contact_skills.runtime import (
    EpisodeRecord,
    FixedStiffness,
    ProcessExecutor,
    SerialExecutor,
    StiffnessSource,
    TrialResult,
    run_trial,
    run_trials,
)
from contact_skills.runtime.trials import shifted, trial_rng
from contact_skills.sim.mujoco_panda import SimulatedPanda
from contact_skills.tasks import peg_in_hole as P
from contact_skills.tasks.teacher import GuidingPlan, record_demonstration

TASK = P.PegInHole()
PAPER = FixedStiffness(P.STIFFNESS)


@pytest.fixture(scope="module")
def dmp() -> ContactDMP:
    par = TASK.params
    robot = SimulatedPanda(P.build_spec(par), seed=0, n_substeps=P.N_SUBSTEPS)
    p0, q0 = P.start_pose(par)
    robot.reset_to_pose(p0, q0)
    plan = GuidingPlan.from_waypoints(p0, q0, P.demonstration_waypoints(par),
                                      np.random.default_rng(0))
    return ContactDMP.fit(record_demonstration(robot, plan, task=P.NAME), 100)


def assert_same_record(a: EpisodeRecord, b: EpisodeRecord) -> None:
    assert a.outcome is b.outcome and a.reason == b.reason
    for name in EpisodeRecord.ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name  # bitwise, NaN included


def assert_same_result(a: TrialResult, b: TrialResult) -> None:
    assert (a.trial, a.seed, a.outcome, a.reason, a.success, a.info, a.verdict) == (
        b.trial, b.seed, b.outcome, b.reason, b.success, b.info, b.verdict)
    assert_same_record(a.record, b.record)


def test_a_trial_is_bitwise_reproducible_and_trials_differ(dmp):
    first = run_trial(TASK, dmp, PAPER, seed=1, trial=0)
    again = run_trial(TASK, dmp, PAPER, seed=1, trial=0)
    assert_same_result(first, again)
    # the teacher's skill at the paper's stiffness inserts the peg (physics, not a script)
    assert first.success and first.failure is None and first.outcome == "finished"
    assert first.verdict is None
    assert len(first.record) == len(dmp.rollout(dt=1e-3))
    other = run_trial(TASK, dmp, PAPER, seed=1, trial=1, keep_record=False)
    assert other.record is None and other.trial == 1
    assert other.info["depth"] != first.info["depth"]  # its own fixture, friction, start, noise


def test_results_do_not_depend_on_the_number_of_workers(dmp):
    seen = []
    serial = run_trials(TASK, dmp, PAPER, [3, 4], seed=7, workers=1)
    parallel = run_trials(TASK, dmp, PAPER, [4, 3], seed=7, workers=2, on_result=seen.append)
    assert [r.trial for r in serial] == [r.trial for r in parallel] == [3, 4]
    assert sorted(r.trial for r in seen) == [3, 4]
    for a, b in zip(serial, parallel, strict=True):
        assert a.seed == 7
        assert_same_result(a, b)
    assert serial[0].record.p.tobytes() != serial[1].record.p.tobytes()
    # an explicit executor is the same as a worker count
    for executor in (SerialExecutor(), ProcessExecutor(2)):
        again = run_trials(TASK, dmp, PAPER, range(3, 5), seed=7, workers=executor)
        assert [r.trial for r in again] == [3, 4]
        for a, b in zip(serial, again, strict=True):
            assert_same_result(a, b)


def test_run_trials_rejects_bad_indices_and_counts(dmp):
    for bad in ([0, 1, 0], [-1], [2, -3]):
        with pytest.raises(ValueError, match="distinct and >= 0"):
            run_trials(TASK, dmp, PAPER, bad)
    with pytest.raises(ValueError, match="workers >= 1"):
        run_trials(TASK, dmp, PAPER, [0], workers=0)
    with pytest.raises(ValueError, match="at least one worker"):
        ProcessExecutor(0)
    assert run_trials(TASK, dmp, PAPER, [], workers=2) == []
    assert run_trials(TASK, dmp, PAPER, range(0)) == []


class _CutoffSource(FixedStiffness):
    """A fixed stiffness made for a 20 Hz wrench low-pass (as a policy is for its training's)."""

    def trial_options(self):
        return {"wrench_cutoff": 20.0}


def test_a_source_s_trial_options_apply_and_cannot_be_overridden(dmp):
    source = _CutoffSource(P.STIFFNESS)
    assert isinstance(source, StiffnessSource)
    with pytest.raises(ValueError, match="wrench_cutoff=20.0.*wrench_cutoff=50.0"):
        run_trials(TASK, dmp, source, [0], wrench_cutoff=50.0)
    with pytest.raises(ValueError, match="wrench_cutoff"):
        run_trials(TASK, dmp, source, [0], wrench_cutoff=None)
    # the same value is no conflict, and the source's option is what the trial runs with
    short = _short(dmp)
    same = run_trials(TASK, short, source, [0], seed=2, wrench_cutoff=20.0)
    implied = run_trials(TASK, short, source, [0], seed=2)
    default = run_trials(TASK, short, PAPER, [0], seed=2)
    explicit = run_trials(TASK, short, PAPER, [0], seed=2, wrench_cutoff=20.0)
    assert_same_result(same[0], implied[0])
    assert_same_result(implied[0], explicit[0])
    assert implied[0].record.p_c.tobytes() != default[0].record.p_c.tobytes()


class _Truncated:
    """A DMP whose rollouts stop after ``n`` samples (the peg's first 0.3 s: free space above
    the hole), for fast trials."""

    def __init__(self, dmp: ContactDMP, n: int = 300) -> None:
        self.dmp, self.n = dmp, n

    def rollout(self, **kwargs) -> Reference:
        ref = self.dmp.rollout(**kwargs)
        n = self.n
        return Reference(t=ref.t[:n], positions=ref.positions[:n],
                         quaternions=ref.quaternions[:n], wrenches=ref.wrenches[:n])


def _short(dmp: ContactDMP) -> _Truncated:
    return _Truncated(dmp)


def test_shifted_moves_positions_by_exactly_the_offset():
    rng = np.random.default_rng(0)
    n = 50
    q = rng.normal(size=(n, 4))
    ref = Reference(t=np.arange(n) * 1e-3, positions=rng.normal(size=(n, 3)),
                    quaternions=q / np.linalg.norm(q, axis=1, keepdims=True),
                    wrenches=rng.normal(size=(n, 6)))
    before = ref.positions.copy()
    offset = (0.01, -0.002, 0.0375)
    out = shifted(ref, offset)
    np.testing.assert_array_equal(out.positions, ref.positions + np.array(offset))
    for name in ("t", "quaternions", "wrenches"):
        np.testing.assert_array_equal(getattr(out, name), getattr(ref, name))
        assert not np.shares_memory(getattr(out, name), getattr(ref, name))
    np.testing.assert_array_equal(ref.positions, before)  # the original is untouched
    np.testing.assert_array_equal(shifted(ref, np.zeros(3)).positions, ref.positions)
    with pytest.raises(ValueError):
        shifted(ref, (0.01, 0.0))


def draw(seed: int, trial: int) -> np.ndarray:
    return trial_rng(seed, trial).random(8)


def test_trial_rng_is_a_function_of_seed_and_trial():
    np.testing.assert_array_equal(draw(3, 5), draw(3, 5))
    streams = [draw(s, i) for s in range(3) for i in range(4)] + [draw(0, 10), draw(10, 0)]
    for a in range(len(streams)):
        for b in range(a):
            assert not np.array_equal(streams[a], streams[b])
    # the trial's draws, the same whether or not other trials ran before
    assert P.sample_trial(trial_rng(2, 1)) == P.sample_trial(trial_rng(2, 1))
    assert P.sample_trial(trial_rng(2, 1)) != P.sample_trial(trial_rng(2, 2))


def _pid(_: int) -> int:
    import os

    return os.getpid()


def test_a_process_executor_keeps_its_workers_until_closed():
    """Calls on one ProcessExecutor share its worker processes (their start-up is paid once per
    run, not per condition); close() ends them and a later call starts new ones."""
    import os

    ex = ProcessExecutor(2)
    first = set(ex.imap_unordered(_pid, range(6)))
    second = set(ex.imap_unordered(_pid, range(6)))
    assert os.getpid() not in first and second <= first
    ex.close()
    third = set(ex.imap_unordered(_pid, range(6)))
    ex.close()
    assert not third & first


def _note_pid_and_sleep(job: tuple[str, float]) -> float:
    """Write this process's pid into the folder ``job[0]``, then sleep ``job[1]`` s."""
    import os
    import time
    from pathlib import Path

    folder, seconds = job
    (Path(folder) / str(os.getpid())).touch()
    time.sleep(seconds)
    return seconds


def test_a_caller_that_stops_early_leaves_no_job_running(tmp_path):
    """Ctrl-C (or an error) in the caller while long jobs run: the workers end with their jobs
    unfinished, not after them and after the queued jobs behind them (a worker that gets its
    own SIGINT would take the next job); the next call starts new workers."""
    import os
    import time

    ex = ProcessExecutor(2)
    results = ex.imap_unordered(_note_pid_and_sleep, [(str(tmp_path), 0.0)]
                                + [(str(tmp_path), 600.0)] * 4)
    assert next(results) == 0.0
    deadline = time.monotonic() + 120
    while len(list(tmp_path.iterdir())) < 2:  # until both workers are in a 600 s job
        assert time.monotonic() < deadline, "the workers did not start"
        time.sleep(0.01)
    results.close()  # what an exception in the caller's loop does to the generator
    workers = {int(p.name) for p in tmp_path.iterdir()}
    for pid in workers:
        with pytest.raises(ProcessLookupError):  # ended and reaped
            os.kill(pid, 0)
    assert not set(ex.imap_unordered(_pid, range(4))) & workers  # new ones
    ex.close()


def _sleep_then_pid(seconds: float) -> int:
    import os
    import time

    time.sleep(seconds)
    return os.getpid()


def test_ctrl_c_interrupts_a_worker_s_job_but_not_an_idle_worker():
    """Ctrl-C reaches every process of the group: an idle worker ignores it (no traceback,
    still there for the next job); a job running in a worker is interrupted, and the caller
    gets the KeyboardInterrupt."""
    import os
    import signal
    import threading

    ex = ProcessExecutor(2)
    workers = set(ex.imap_unordered(_sleep_then_pid, [0.2, 0.2]))
    for pid in workers:
        os.kill(pid, signal.SIGINT)
    assert set(ex.imap_unordered(_sleep_then_pid, [0.2, 0.2])) <= workers  # they survived
    results = ex.imap_unordered(_sleep_then_pid, [600.0, 600.0])
    stop = threading.Event()

    def keep_pressing() -> None:  # until the jobs run: a press before that is ignored
        while not stop.wait(0.5):
            for pid in workers:
                try:
                    os.kill(pid, signal.SIGINT)
                except ProcessLookupError:  # already ended
                    pass

    threading.Thread(target=keep_pressing, daemon=True).start()
    try:
        with pytest.raises(KeyboardInterrupt):
            next(results)
    finally:
        stop.set()
        ex.close()


class _DoneTask:
    """A task whose own criterion is always met (a peg that is in, whatever happened)."""

    def judge(self, record, scene, sample):
        from contact_skills.runtime import Judgement

        return Judgement(success=True, measurements={"depth": 0.007})


class _Ended:
    """An execution that ended as ``outcome``."""

    def __init__(self, outcome, reason=None) -> None:
        self.outcome, self.reason = outcome, reason

    def record(self):
        from contact_skills.runtime import EpisodeRecord

        z = np.zeros((2, 3))
        q = np.tile([1.0, 0, 0, 0], (2, 1))
        return EpisodeRecord(t=np.arange(2) * 1e-3, p=z, q=q, wrench=np.zeros((2, 6)),
                             K=np.zeros((2, 6)), p_c=z, q_c=q, outcome=self.outcome,
                             reason=self.reason)


@pytest.mark.parametrize("error_is_failure", [True, False])
def test_a_robot_error_fails_a_done_task_unless_told_otherwise(error_is_failure):
    """The paper's labels: an episode that ended in a robot error is an error, not a success,
    even after the task was done (``ERROR_IS_FAILURE``); the depth-only reading is the knob's
    other value. Termination is the task's own business (the peg's depth rule ignores it)."""
    from contact_skills.runtime import Outcome
    from contact_skills.runtime.trials import ERROR_IS_FAILURE, Trial

    assert ERROR_IS_FAILURE is True
    ends = {"finished": _Ended(Outcome.FINISHED),
            "error": _Ended(Outcome.ERROR, "joint_acceleration_discontinuity"),
            "terminated": _Ended(Outcome.TERMINATED, "Fz")}
    got = {name: Trial(task=_DoneTask(), sample=None, seed=0, trial=3, robot=None, execution=ex,
                       error_is_failure=error_is_failure).result() for name, ex in ends.items()}
    assert got["finished"].success and got["terminated"].success
    assert got["error"].success is not error_is_failure
    assert all(r.info == {"task_done": True, "depth": 0.007} for r in got.values())
    if error_is_failure:
        assert got["error"].failure == "error: joint_acceleration_discontinuity"
        assert got["error"].verdict is None  # the task itself was done
