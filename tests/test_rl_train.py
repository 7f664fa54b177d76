"""Training runs: the paper's SAC settings, checkpoints, resume (also after kill -9), evaluation."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import torch

from contact_skills.rl.env import ContactSkillEnv, default_dmp
from contact_skills.rl.policy import PolicyStiffness, load_policy, run_env_kwargs
from contact_skills.rl.sac import PAPER_SAC, PaperSAC, paper_learning_rate
from contact_skills.rl.train import train
from contact_skills.runtime import FixedStiffness, get_task, run_trial, run_trials
from contact_skills.storage.store import Store
from contact_skills.tasks import peg_in_hole as P

FAST_ENV = {"policy_period": 100}  # 132 steps per peg episode: episodes end within a short run


@pytest.fixture(scope="module")
def peg_dmp(tmp_path_factory):
    return default_dmp("peg-in-hole", cache_dir=tmp_path_factory.getbasetemp() / "dmp-cache")


def test_paper_hyper_parameters():
    assert PAPER_SAC["policy_kwargs"]["net_arch"] == {"pi": [256] * 3, "qf": [256] * 3}
    assert PAPER_SAC["policy_kwargs"]["activation_fn"] is torch.nn.ReLU
    assert PAPER_SAC["ent_coef"] == 0.05
    lr = paper_learning_rate()
    assert lr(1.0) == pytest.approx(3.3e-3) and lr(0.0) == pytest.approx(3e-4)
    assert lr(0.5) == pytest.approx((3.3e-3 + 3e-4) / 2)


class _Stop(Exception):
    pass


def test_interrupted_run_resumes_with_the_same_step_count(tmp_path, peg_dmp):
    run_dir = tmp_path / "run"
    store = Store(tmp_path / "db.sqlite")
    dmp_id = store.add_dmp(peg_dmp, store.add_demonstration(_demo_stub()))

    def stop_at_first_checkpoint(d):
        if "checkpoint" in d:
            raise _Stop

    with pytest.raises(_Stop):
        train("peg-in-hole", dmp_id, steps=300, seed=1, run_dir=run_dir, store=store,
              checkpoint_every=150, env_kwargs=FAST_ENV, progress=stop_at_first_checkpoint,
              threads=1)
    run = store.list_training_runs()[0]
    assert run["status"] == "interrupted" and run["steps"] == 150
    assert store.latest_checkpoint(run["id"])["step"] == 150
    first = run["cpu_seconds"]  # what the interrupted session cost
    assert first > 0

    own = time.process_time()
    info = train(run_dir=run_dir, store=store, run_id=run["id"], threads=1)
    own = time.process_time() - own
    # the resumed session adds its cost: the learner's (this process) and its environment's
    assert store.get_training_run(run["id"])["cpu_seconds"] - first >= own > 0
    assert info.resumed_from == 150 and info.steps == 300 and info.total_steps == 300
    assert store.get_training_run(run["id"])["status"] == "finished"
    assert [c["step"] for c in store.connection.execute(
        "SELECT step FROM checkpoints ORDER BY id")] == [150, 300]
    model = PaperSAC.load(info.checkpoint, device="cpu")
    assert model.num_timesteps == 300 and model._total_timesteps == 300  # schedule continued
    curve = store.learning_curve(run["id"])
    assert curve["episode"].tolist() == list(range(len(curve["episode"])))
    assert len(curve["step"]) >= 2
    n_ref = len(peg_dmp.rollout(dt=1e-3).t)
    assert np.all(curve["length"] == -(-n_ref // 100))  # whole episodes, one step per 100 cycles
    with open(run_dir / "learning_curve.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == curve["step"].tolist()
    assert len(list((run_dir / "checkpoints").glob("replay_*.pkl"))) == 1

    # the policy is evaluated on the same trials a fixed stiffness is, K(t) recorded
    checkpoint = info.checkpoint
    assert str(checkpoint) == store.latest_checkpoint(run["id"])["path"]
    source = PolicyStiffness(checkpoint)
    assert run_env_kwargs(checkpoint) == {"policy_period": 100, "rate_limit": "cycle"}
    assert source.period == 100 and source.rate_limit == "cycle" and source.trial_options() == {}
    task = get_task("peg-in-hole")
    dmp = store.get_dmp(dmp_id)
    res = run_trials(task, dmp, source, range(1), seed=7)
    fixed = run_trial(task, peg_dmp, FixedStiffness(P.STIFFNESS), seed=7, trial=0)
    np.testing.assert_array_equal(res[0].record.p[0], fixed.record.p[0])
    assert res[0].record.K.shape == (len(res[0].record), 6)
    # from the run's K0, one rate-limited step toward the first action in the first cycle
    from contact_skills.control.gains import PAPER_LIMITS

    assert np.all(np.abs(res[0].record.K[0] - P.STIFFNESS) <= PAPER_LIMITS.max_step)
    # ... and a trial under the policy is the training environment's episode of that trial
    env = ContactSkillEnv(task, dmp, seed=7, **run_env_kwargs(checkpoint))
    obs, _ = env.reset(options={"trial": 0})
    model, done = load_policy(str(checkpoint)), False
    while not done:
        obs, _, done, _, step_info = env.step(model.predict(obs, deterministic=True)[0])
    rec = env.trial.execution.record()
    assert (step_info["outcome"], step_info["is_success"]) == (res[0].outcome, res[0].success)
    assert rec.K.tobytes() == res[0].record.K.tobytes()
    assert rec.p.tobytes() == res[0].record.p.tobytes()
    with pytest.raises(ValueError, match="no policy at"):
        PolicyStiffness(tmp_path / "missing.zip")
    store.close()


def test_resume_refuses_other_settings(tmp_path, peg_dmp):
    (tmp_path / "r").mkdir()
    train("peg-in-hole", peg_dmp, steps=20, run_dir=tmp_path / "r", checkpoint_every=20,
          env_kwargs=FAST_ENV, subprocess=False, threads=1)
    with pytest.raises(ValueError, match="steps=20"):
        train("peg-in-hole", steps=40, run_dir=tmp_path / "r")
    with pytest.raises(ValueError, match="needs run_dir"):
        train("peg-in-hole")


@pytest.mark.slow
def test_resume_after_kill_9(tmp_path, peg_dmp):
    run_dir = tmp_path / "run"
    code = textwrap.dedent(f"""
        from contact_skills.rl.env import default_dmp
        from contact_skills.rl.train import train
        if __name__ == "__main__":
            dmp = default_dmp("peg-in-hole", cache_dir={str(tmp_path_cache(tmp_path))!r})
            train("peg-in-hole", dmp, steps=600, run_dir={str(run_dir)!r}, checkpoint_every=150,
                  env_kwargs={FAST_ENV!r}, threads=1)
        """)
    script = tmp_path / "job.py"
    script.write_text(code)
    default_dmp("peg-in-hole", cache_dir=tmp_path_cache(tmp_path))
    proc = subprocess.Popen([sys.executable, str(script)], start_new_session=True)
    try:
        deadline = time.time() + 300
        while not list((run_dir / "checkpoints").glob("model_300.json")):
            assert proc.poll() is None and time.time() < deadline
            time.sleep(0.2)
        time.sleep(1.0)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the job, its env subprocess and forkserver
        proc.wait()
    info = train(run_dir=run_dir, threads=1)
    assert info.resumed_from >= 300 and info.steps == 600
    assert PaperSAC.load(info.checkpoint, device="cpu")._total_timesteps == 600


def tmp_path_cache(tmp_path):
    return tmp_path / "dmp-cache"


def _demo_stub():
    from contact_skills.core.examples import synthetic_demonstration

    return synthetic_demonstration(duration=2.0, rate=100.0)
