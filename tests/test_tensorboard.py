"""train(tensorboard=DIR): SB3's scalars and the task's success per episode, read back from the
event file."""

from __future__ import annotations

import csv

import pytest

from contact_skills.rl.env import default_dmp
from contact_skills.rl.train import MissingExtra, train

FAST_ENV = {"policy_period": 100}  # 132 steps per peg episode, as in test_rl_train


def test_training_logs_sb3_and_task_scalars(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    dmp = default_dmp("peg-in-hole", cache_dir=tmp_path / "dmp-cache")
    info = train("peg-in-hole", dmp, steps=300, seed=1, run_dir=tmp_path / "run",
                 checkpoint_every=150, env_kwargs=FAST_ENV, threads=1,
                 tensorboard=tmp_path / "tb")
    assert info.episodes == 2  # two peg episodes (133 steps each) end within 300
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "rollout/success_rate", "time/fps"} <= tags, tags
    assert "train/actor_loss" in tags and "train/critic_loss" in tags, tags
    with open(tmp_path / "run" / "learning_curve.csv") as f:
        curve = list(csv.DictReader(f))
    # one value per episode, at the step it ended: the learning curve's
    for tag, key in (("task/success", "success"), ("task/return", "ret"),
                     ("task/length", "length")):
        logged = [(e.step, e.value) for e in events.Scalars(tag)]
        assert logged == [(int(r["step"]), pytest.approx(float(r[key]))) for r in curve], tag
    assert {e.value for e in events.Scalars("task/success")} <= {0.0, 1.0}
    rates = events.Scalars("checkpoint/success_rate")
    assert [e.step for e in rates] == [150, 300]
    first = [int(r["success"]) for r in curve if int(r["step"]) <= 150]
    assert rates[0].value == pytest.approx(sum(first) / len(first))


def test_tensorboard_missing_is_one_clear_error(tmp_path, monkeypatch):
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "tensorboard" else find_spec(name, *a))
    with pytest.raises(MissingExtra, match=r"viz"):
        train("peg-in-hole", steps=10, run_dir=tmp_path / "run", tensorboard=tmp_path / "tb")
    assert not (tmp_path / "run").exists()  # refused before any file is written


def test_cli_without_tensorboard_says_which_extra_in_one_line(tmp_path, monkeypatch):
    import importlib.util

    from typer.testing import CliRunner

    from contact_skills.cli.app import app

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "tensorboard" else find_spec(name, *a))
    for extra in ((), ("--seeds", "1,2")):
        result = CliRunner().invoke(app, ["train", "--steps", "10", "--tensorboard",
                                          str(tmp_path / "tb"), "--run-dir", str(tmp_path / "r"),
                                          "--db", str(tmp_path / "cs.db"), *extra])
        assert result.exit_code == 1 and result.stdout == ""
        assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1
        assert 'pip install -e ".[viz]"' in result.stderr, result.stderr
    assert not (tmp_path / "r").exists() and not (tmp_path / "cs.db").exists()
