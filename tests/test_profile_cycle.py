"""``bench/profile_cycle.py`` runs: its profiled cycles, its bare replay and its twins stay the
full stack's bit for bit (the bench raises otherwise). Its figures are not judged here."""

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "bench" / "profile_cycle.py"


def test_the_cycle_profile_runs_the_full_stacks_states():
    done = subprocess.run([sys.executable, str(BENCH), "--n", "20", "--repeats", "1", "--json"],
                          capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["contacts"] > 0 and out["solver_iterations"] > 0
    assert min(out["cycles_per_s"].values()) > 0
    assert set(out["parts_us"]) >= {"IK + joint impedance", "FCI checks", "physics",
                                    "sensor model"}
    assert out["physics_parts_us"]["collision narrow-phase"] > 0
