"""What a result records of its platform (issue 29): the versions, the CPU and the commit."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from contact_skills.core import provenance as P
from contact_skills.core.provenance import LIBRARIES, provenance, provenance_line

KEYS = {"python", *LIBRARIES, "contact-skills", "cpu", "machine", "system", "commit", "dirty"}


def test_provenance_names_versions_cpu_and_commit():
    p = provenance()
    assert set(p) == KEYS
    assert p["python"] == ".".join(map(str, sys.version_info[:3]))
    import mujoco
    import numpy

    assert p["mujoco"] == mujoco.__version__ and p["numpy"] == numpy.__version__
    assert p["commit"] is None or re.fullmatch(r"[0-9a-f]{40}", p["commit"])
    assert (p["dirty"] is None) if p["commit"] is None else isinstance(p["dirty"], bool)
    json.dumps(p)  # it goes into results.json as it is
    line = provenance_line(p)
    assert line.startswith("Measured with: ") and f"mujoco {p['mujoco']}" in line
    assert "\n" not in line


def test_a_checkout_gives_the_commit_of_the_package_source():
    """In a git checkout (this suite's usual case) the commit is the source tree's HEAD."""
    head = subprocess.run(["git", "-C", str(P._SOURCE), "rev-parse", "HEAD"],
                          capture_output=True, text=True, check=False)
    if head.returncode != 0:
        pytest.skip("the package is not imported from a git checkout")
    commit, dirty = P.git_commit()
    assert commit == head.stdout.strip() and isinstance(dirty, bool)


def test_outside_a_checkout_or_without_git_it_is_none(tmp_path, monkeypatch):
    # the package's files copied out of any checkout: no commit, no exception
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); "
            "from contact_skills.core import provenance as P; "
            "print(json.dumps({**P.provenance(), 'file': P.__file__}))")
    pkg = tmp_path / "site" / "contact_skills" / "core"
    pkg.mkdir(parents=True)
    src = Path(P.__file__).parent
    (pkg.parent / "__init__.py").write_text((src.parent / "__init__.py").read_text())
    for name in ("__init__.py", "provenance.py"):
        (pkg / name).write_text((src / name).read_text())
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "site")], cwd=tmp_path,
                          capture_output=True, text=True, check=True)
    p = json.loads(done.stdout)
    assert Path(p["file"]) == pkg / "provenance.py"  # the copy, not the installed package
    assert p["commit"] is None and p["dirty"] is None and set(p) - {"file"} == KEYS
    # git absent from PATH
    monkeypatch.setenv("PATH", str(tmp_path / "nowhere"))
    assert P.git_commit() == (None, None)
    assert set(provenance()) == KEYS


def test_a_result_without_a_record_says_so():
    assert provenance_line(None).startswith("Measured with: not recorded")
    line = provenance_line({"commit": "a" * 40, "dirty": True, "python": "3.11.7"})
    assert line.startswith("Measured with: commit aaaaaaa (dirty), Python 3.11.7, mujoco absent")


def test_the_cost_and_convergence_reports_open_with_it(tmp_path):
    from contact_skills.experiments import Settings, cost
    from contact_skills.experiments import convergence as C

    measured = {"cpu_per_trial": {"peg-in-hole": 1.0, "adhesive-strip": 2.0},
                "cpu_per_step": 0.01, "sample": 2, "train_steps": 200}
    path = cost.write_report(tmp_path / "cost", measured, {"paper mode": Settings.paper_mode()})
    saved = json.loads((tmp_path / "cost" / "results.json").read_text())
    assert set(saved["provenance"]) == KEYS
    assert path.read_text().splitlines()[0] == provenance_line(saved["provenance"])

    ref = C.REFERENCE.label
    rows = [{"setting": s, "task": "t", "condition": "c", "teacher": 0, "trial": i,
             "success": True, "ending": "finished", "rms_force": None if s == ref else 0.1,
             "peak_force": 10.0, "penetration": 1e-5, "error": False, "cycles": 1000,
             "cpu_seconds": 1.0} for s in (ref, "a") for i in range(3)]
    summary = C.summarise(rows)
    result = {"reference": ref, "choice": C.choose(summary), "summary": summary}
    text = C.write_report(tmp_path, result, {})
    saved = json.loads((tmp_path / "results.json").read_text())
    assert text.splitlines()[0] == provenance_line(saved["provenance"])
    assert (tmp_path / "report.md").read_text() == text
