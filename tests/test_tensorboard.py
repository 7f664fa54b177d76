"""train(tensorboard=DIR): SB3's scalars and the task's success per episode, read back from the
event file; reproduce's trainings log the same into their run folders, with each checkpoint's
validation success rate."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from contact_skills.core.extras import MissingExtra
from contact_skills.experiments.settings import STRIP, Settings
from contact_skills.rl.env import default_dmp
from contact_skills.rl.train import train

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


TRAININGS = Settings.quick_mode(demo_seeds=(0,), peg_basis=(100,), sac_steps=300, sac_seeds=(1,))
"""One strip training of 300 steps, checkpoints at 250 and 300, one validation trial each."""


def _runs(db):
    """Per training seed: the learning curve and each checkpoint's step and policy parameters
    (the bytes of every tensor)."""
    import io
    import zipfile

    import torch

    from contact_skills.storage.store import Store

    out = {}
    with Store(db) as store:
        for run in store.list_training_runs():
            weights = []
            for c in store.list_checkpoints(run["id"]):
                with zipfile.ZipFile(c["path"]) as z:
                    state = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
                weights.append((c["step"], {k: v.numpy().tobytes() for k, v in state.items()}))
            out[run["config"]["seed"]] = (store.learning_curve(run["id"]), weights)
    return out


def test_reproduce_s_trainings_log_into_their_run_folders(tmp_path, monkeypatch):
    """The SAC stage's path (the background training, then the checkpoint choice): the run's
    ``tensorboard/`` folder holds SB3's scalars, the task's success per episode at the steps of
    the stored learning curve, and each checkpoint's validation success rate at its step; the
    choice made again runs nothing and logs it once. Without tensorboard the same training
    trains the same curve and checkpoints and writes no events."""
    pytest.importorskip("tensorboard")
    import importlib.util
    import shutil

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from contact_skills.experiments.background_trainings import BackgroundTraining
    from contact_skills.experiments.dmps import stage_dmps
    from contact_skills.experiments.sac import _sac_run
    from contact_skills.experiments.trainings import trained_run
    from contact_skills.storage.store import Store

    db = tmp_path / "s.db"
    with Store(db) as store:
        dmps = stage_dmps(store, TRAININGS)
    shutil.copyfile(db, tmp_path / "plain.db")
    with BackgroundTraining(db, dmps, TRAININGS, tmp_path / "runs") as training:
        training.wait()
    with Store(db) as store:
        sac = _sac_run(store, dmps, TRAININGS, STRIP, 1, tmp_path / "runs")
        [run] = store.list_training_runs()
        curve, counts = store.learning_curve(run["id"]), store.counts()
        assert _sac_run(store, dmps, TRAININGS, STRIP, 1, tmp_path / "runs") == sac
        assert store.counts() == counts  # chosen again: nothing ran
    folder = Path(run["config"]["run_dir"]) / "tensorboard"
    assert sac["tensorboard"] == str(folder)
    events = EventAccumulator(str(folder))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "rollout/success_rate", "time/fps", "train/actor_loss",
            "train/critic_loss"} <= tags, tags
    assert len(curve["step"]) >= 1
    assert [(e.step, e.value) for e in events.Scalars("task/success")] == [
        (int(s), float(k)) for s, k in zip(curve["step"], curve["success"], strict=True)]
    assert [r["step"] for r in sac["validation"]] == [250, 300]
    assert [(e.step, e.value) for e in events.Scalars("validation/success_rate")] == [
        (r["step"], pytest.approx(r["successes"] / r["n"])) for r in sac["validation"]]

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "tensorboard" else find_spec(name, *a))
    with Store(tmp_path / "plain.db") as store:
        trained_run(store, dmps, TRAININGS, STRIP, 1, tmp_path / "plain")
        plain = _sac_run(store, dmps, TRAININGS, STRIP, 1, tmp_path / "plain")
    assert plain["tensorboard"] is None and plain["validation"] == sac["validation"]
    assert not list((tmp_path / "plain").rglob("*tfevents*"))
    (logged_curve, logged), (plain_curve, weights) = _runs(db)[1], _runs(tmp_path / "plain.db")[1]
    for key in curve:
        assert np.array_equal(logged_curve[key], plain_curve[key]), key
    assert logged == weights
