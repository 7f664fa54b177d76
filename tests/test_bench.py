"""The bench scripts run: a few cycles or steps of each, so that a change to the code they
drive breaks a test rather than the next measurement (``bench/control_loop.py`` once stopped
every scene on an FCI error and no test saw it). Their figures are not judged here: targets are
for the benches to print, on an idle machine, never for timed tests."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"


def run_bench(name: str, *args: str, timeout: float) -> subprocess.CompletedProcess:
    """``python bench/NAME ARGS``; its exit code says whether its targets were met (1 if not),
    so only a crash (a traceback) fails here."""
    done = subprocess.run([sys.executable, str(BENCH / name), *args], check=False,
                          capture_output=True, text=True, timeout=timeout)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode in (0, 1), (done.returncode, done.stderr)
    return done


def load(name: str):
    """The bench module ``name`` imported (its constants), without running it."""
    spec = importlib.util.spec_from_file_location(Path(name).stem, BENCH / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_control_loop_bench_presses_every_scene_without_an_error():
    """Every scene's tool reaches the bench's press force and its execution runs the timed
    cycles with no FCI error; the figures it derives are positive."""
    from contact_skills.tasks import peg_in_hole

    out = json.loads(run_bench("control_loop.py", "--n", "30", "--repeats", "1", "--json",
                               timeout=300).stdout)
    bench = load("control_loop.py")
    assert [s["scene"] for s in out["scenes"]] == list(bench.SCENES)
    for s in out["scenes"]:
        assert s["error"] is None, (s["scene"], s["error"])
        assert s["contacts"] > 0 and s["force_N"] == pytest.approx(bench.PRESS_FORCE, rel=0.2)
        assert min(s["full_cycles_per_s"], s["bare_cycles_per_s"]) > 0
        assert np.isfinite(s["us_per_cycle"]["robot_rest"])
    models = out["peg_collision_models"]
    assert models["ceiling_full_cycles_per_s"] > 0
    assert any(s["n_substeps"] == peg_in_hole.N_SUBSTEPS for s in out["scenes"])


@pytest.mark.slow
def test_the_dmp_fit_bench_reports_every_figure():
    """``--quick`` (no dense baseline): every figure line is printed. Slow: it fits 10,000
    basis functions several times."""
    out = run_bench("dmp_fit.py", "--quick", timeout=900).stdout
    for figure in ("fit N=10,000", "fit peak memory N=10,000", "rollout 20 s at 1 kHz"):
        assert figure in out, out


@pytest.mark.slow
def test_the_train_throughput_bench_measures_every_configuration():
    """The smallest run the bench takes: every training configuration and both learner
    thread counts measured, with positive rates."""
    out = json.loads(run_bench("train_throughput.py", "--env-steps", "30", "--updates", "5",
                               "--train-steps", "2100", "--reference-steps", "50", "--json",
                               timeout=1800).stdout)
    assert len(out["train"]) == 4 and [lr["threads"] for lr in out["learner"]] == [1, 2]
    assert all(r["steps_per_s"] > 0 for r in out["train"].values())
    assert out["env"]["steps_per_s"] > 0 and out["projected_40k_s"] > 0
