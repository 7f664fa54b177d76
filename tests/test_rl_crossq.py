"""CrossQ as a training option (``train --algo crossq``): the paper's networks, the overlap, its
runs resume, and its checkpoints load wherever a SAC policy does."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("sb3_contrib")

from contact_skills.rl.env import default_dmp
from contact_skills.rl.policy import load_policy
from contact_skills.rl.sac import (
    PAPER_CROSSQ,
    PaperSAC,
    crossq_class,
    make_learner,
    saved_algo,
)
from contact_skills.rl.train import train

FAST_ENV = {"policy_period": 100}  # 132 steps per peg episode


class _Stop(Exception):
    pass


def test_crossq_keeps_the_papers_networks_and_entropy():
    assert PAPER_CROSSQ["policy_kwargs"]["net_arch"] == {"pi": [256] * 3, "qf": [256] * 3}
    assert PAPER_CROSSQ["policy_kwargs"]["activation_fn"] is torch.nn.ReLU
    assert PAPER_CROSSQ["ent_coef"] == 0.05
    with pytest.raises(ValueError, match="unknown learner 'td3'"):
        make_learner("td3", None, total_steps=10)


def test_crossq_run_overlaps_resumes_and_loads_as_a_policy(tmp_path):
    dmp = default_dmp("peg-in-hole", cache_dir=tmp_path / "dmp-cache")
    run_dir = tmp_path / "run"

    def stop_at_first_checkpoint(d):
        if "checkpoint" in d:
            raise _Stop

    with pytest.raises(_Stop):
        train("peg-in-hole", dmp, steps=160, run_dir=run_dir, checkpoint_every=120,
              env_kwargs=FAST_ENV, progress=stop_at_first_checkpoint, threads=1, algo="crossq")
    assert json.loads((run_dir / "config.json").read_text())["algo"] == "crossq"
    with pytest.raises(ValueError, match="algo='crossq'"):
        train(run_dir=run_dir, algo="sac")
    info = train(run_dir=run_dir, threads=1)  # the run's own learner
    assert info.resumed_from == 120 and info.steps == 160
    assert saved_algo(info.checkpoint) == "crossq"
    model = PaperSAC.load(info.checkpoint, device="cpu")  # what existing loaders call
    assert isinstance(model, crossq_class()) and model.num_timesteps == 160
    # one update per transition after learning_starts (SB3's resume may start one step late)
    assert model.policy_delay == 3 and 59 <= model._n_updates <= 160 - 100
    policy = load_policy(str(info.checkpoint))
    obs = np.zeros(policy.observation_space.shape, np.float32)
    a1, _ = policy.predict(obs, deterministic=True)
    a2, _ = policy.predict(obs, deterministic=True)
    assert a1.shape == (6,) and np.array_equal(a1, a2)  # batch renorm in evaluation mode


def test_a_sac_run_stays_sac(tmp_path):
    dmp = default_dmp("peg-in-hole", cache_dir=tmp_path / "dmp-cache")
    info = train("peg-in-hole", dmp, steps=20, run_dir=tmp_path / "r", checkpoint_every=20,
                 env_kwargs=FAST_ENV, subprocess=False, threads=1)
    assert json.loads((tmp_path / "r" / "config.json").read_text())["algo"] == "sac"
    assert saved_algo(info.checkpoint) == "sac"
    assert type(PaperSAC.load(info.checkpoint, device="cpu")) is PaperSAC


def test_crossq_without_sb3_contrib_is_one_clear_error(tmp_path, monkeypatch):
    crossq_class.cache_clear()
    monkeypatch.setitem(sys.modules, "sb3_contrib", None)
    try:
        with pytest.raises(ImportError, match=r"contact-skills\[crossq\]"):
            train("peg-in-hole", steps=20, run_dir=tmp_path / "r", algo="crossq")
        assert not (tmp_path / "r").exists()
    finally:
        crossq_class.cache_clear()
