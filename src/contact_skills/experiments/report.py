"""``report.md``: the paper's Table I with our numbers beside it, and everything behind them.

:func:`write_report` reads only the results dictionary of
:func:`contact_skills.experiments.reproduction.reproduce` (also saved as ``results.json``), so a
report can be rewritten from a saved run. Every sentence that compares us with the paper is
computed from the numbers (rank orders, 95 % Wilson intervals, the offset's effect per method,
the comparisons of :mod:`.comparisons`), none is written in advance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import pairwise
from pathlib import Path
from typing import Any

from contact_skills.core.provenance import provenance_line
from contact_skills.experiments.comparisons import (
    METHOD,
    NOT_JUDGED,
    ablation,
    baseline_verdict,
    compare,
    family,
    method_table,
    pct,
    peg_sac_rows,
    points,
    row_interval,
    seed_cell,
)
from contact_skills.experiments.failure_analysis import section as failure_section
from contact_skills.experiments.settings import reproduce_command
from contact_skills.experiments.statistics import ALPHA, Paired, verdict

__all__ = ["PAPER_PEG", "PAPER_STRIP", "baselines_section", "cell_failures", "errors_split",
           "figure", "knob_value", "sensitivity_section", "stage_times", "summary_paragraph",
           "sweep_section", "table_rows", "videos_section", "write_fidelity_report",
           "write_report"]

PAPER_PEG = {100: 0.92, 1_000: 0.79, 10_000: 0.50}
"""Table I, peg-in-hole: success by basis count (100 trials each)."""
PAPER_STRIP = {"original": {"low": 0.00, "middle": 0.72, "high": 0.96, "SAC": 0.97},
               "offset": {"low": 0.00, "middle": 0.61, "high": 0.73, "SAC": 0.93}}
"""Table I, adhesive strip: success per method, original and with the 1 mm shift."""
_METHODS = ("low", "middle", "high", "SAC")
_STIFF = {"low": "(50, 0.5)", "middle": "(605, 13)", "high": "(2000, 40)", "SAC": ""}


def _ours(r: Mapping[str, Any] | None) -> str:
    """A cell of ours: the rate with its counts; for a row of one policy (a baseline, or SAC
    trained once, which says so) the Wilson interval of its trials; for a learned row of
    several training seeds the rates across them (:func:`.comparisons.seed_cell`: trials of
    different policies are not alike, so no interval pools them); the spread across
    demonstrations where there are several."""
    if r is None or not r.get("n"):
        return "not run"
    text = f"**{pct(r['success_rate'])}** ({r['successes']}/{r['n']}"
    seeds = len(r.get("per_train_seed", ()))
    lo, hi = row_interval(r)
    trials = f"; {pct(lo)}-{pct(hi)}" if seeds < 2 else ""  # one policy's trials: Wilson
    text += trials + (f"; {seed_cell(r)})" if seeds else ")")
    # a SAC row's per_demo holds one entry per training seed and demonstration: a spread
    # "across demos" of one demonstration would be the seeds' again
    if len({d["demo_seed"] for d in r.get("per_demo", ())}) > 1:
        what = "demos" if len(r.get("per_train_seed", ())) <= 1 else "demo x training seed"
        text += (f"; {what} {pct(r['rate_min'])}-{pct(r['rate_max'])}, "
                 f"sd {100 * r['rate_sd']:.0f} pts")
    return text


def _strip_cells(results: Mapping[str, Any]) -> dict[tuple[str, str], Mapping[str, Any]]:
    """(method, "original" | "offset") -> condition summary."""
    rows = list(results["strip"]) + list(results["sac"]["evaluations"])
    out = {}
    for r in rows:
        if r["offset_y"] in (0.0, 0.001):
            out[(r["method"], "original" if r["offset_y"] == 0 else "offset")] = r
    return out


def table_rows(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Every cell of Table I: ``group``, ``key``, ``paper``, ``ours`` (summary or ``None``)."""
    peg = {r["n_basis"]: r for r in results["peg"]}
    cells = _strip_cells(results)
    rows = [{"group": "peg", "key": n, "paper": p, "ours": peg.get(n)}
            for n, p in PAPER_PEG.items()]
    for where in ("original", "offset"):
        rows += [{"group": where, "key": m, "paper": PAPER_STRIP[where][m],
                  "ours": cells.get((m, where))} for m in _METHODS]
    return rows


def _order(items: Sequence[tuple[Any, float]]) -> str:
    """``"a > b = c"``: items sorted by value, ties (equal values) joined by ``=``."""
    s = sorted(items, key=lambda kv: -kv[1])
    text = str(s[0][0])
    for (_, prev), (k, v) in pairwise(s):
        text += (" = " if abs(v - prev) < 1e-12 else " > ") + str(k)
    return text


def _concordance(paper: Sequence[float], ours: Sequence[float]) -> tuple[int, int]:
    """Pairs ordered the same way in both (ties in either count as not discordant only if tied
    in both) and the number of pairs the paper orders strictly."""
    same = total = 0
    for i in range(len(paper)):
        for j in range(i + 1, len(paper)):
            dp = paper[i] - paper[j]
            if abs(dp) < 1e-12:
                continue
            total += 1
            if (ours[i] - ours[j]) * dp > 0:
                same += 1
    return same, total


def summary_paragraph(results: Mapping[str, Any]) -> str:
    """One paragraph on where we agree with the paper and where not, from the numbers."""
    rows = [r for r in table_rows(results) if r["ours"] is not None and r["ours"].get("n")]
    if not rows:
        return "No condition of Table I has been run yet."
    parts = []
    inside = [r for r in rows if row_interval(r["ours"])[0] - 1e-9 <= r["paper"]
              <= row_interval(r["ours"])[1] + 1e-9]
    n_min = min(r["ours"]["n"] for r in rows)
    n_max = max(r["ours"]["n"] for r in rows)
    n_txt = f"{n_min}" if n_min == n_max else f"{n_min}-{n_max}"
    parts.append(f"The paper's success rate lies inside our 95 % interval in {len(inside)} of "
                 f"{len(rows)} cells of Table I ({n_txt} trials per condition).")
    for group, label in (("peg", "Peg-in-hole by basis count"),
                         ("original", "Strip, original"), ("offset", "Strip, 1 mm offset")):
        g = [r for r in rows if r["group"] == group]
        if len(g) < 2:
            continue
        name = (lambda r: f"{r['key']:,}") if group == "peg" else (lambda r: r["key"])
        paper_order = _order([(name(r), r["paper"]) for r in g])
        our_order = _order([(name(r), r["ours"]["success_rate"]) for r in g])
        same, total = _concordance([r["paper"] for r in g],
                                   [r["ours"]["success_rate"] for r in g])
        verdict = ("the same rank order" if same == total else
                   f"{same} of the paper's {total} strict pairwise orderings")
        parts.append(f"{label}: the paper has {paper_order}, we have {our_order} ({verdict}).")
    cells = {(r["group"], r["key"]): r for r in rows}
    drops = {m: (cells[("original", m)]["ours"]["success_rate"]
                 - cells[("offset", m)]["ours"]["success_rate"])
             for m in _METHODS if ("original", m) in cells and ("offset", m) in cells}
    if drops:
        worse = [m for m, d in drops.items() if d > 0]
        best_off = max((m for m in _METHODS if ("offset", m) in cells),
                       key=lambda m: cells[("offset", m)]["ours"]["success_rate"])
        parts.append(
            "The 1 mm offset lowers our success for "
            + (", ".join(worse) if worse else "no method")
            + f" (paper: middle, high and SAC); with the offset {best_off} is our most "
            f"successful method (paper: SAC).")
    far = max(rows, key=lambda r: abs(r["ours"]["success_rate"] - r["paper"]))
    key = f"{far['key']:,} basis" if far["group"] == "peg" else f"{far['key']}, {far['group']}"
    parts.append(f"The largest difference is {key}: {pct(far['ours']['success_rate'])} "
                 f"against the paper's {pct(far['paper'])}.")
    return " ".join(parts)


def _table(results: Mapping[str, Any]) -> str:
    rows = table_rows(results)
    peg = [r for r in rows if r["group"] == "peg"]
    orig = [r for r in rows if r["group"] == "original"]
    off = [r for r in rows if r["group"] == "offset"]
    lines = [("| # BFs | paper | ours | stiffness (K^p, K^o) | paper | ours | paper, 1 mm shift "
              "| ours, 1 mm shift |"), "|---:|---:|---|---|---:|---|---:|---|"]
    for i in range(4):
        left = (f"| {peg[i]['key']:,} | {pct(peg[i]['paper'])} | {_ours(peg[i]['ours'])} "
                if i < len(peg) else "| - | - | - ")
        m = orig[i]["key"]
        lines.append(left + f"| {m} {_STIFF[m]} | {pct(orig[i]['paper'])} | "
                     f"{_ours(orig[i]['ours'])} | {pct(off[i]['paper'])} | "
                     f"{_ours(off[i]['ours'])} |")
    return "\n".join(lines)


def _failures(results: Mapping[str, Any]) -> str:
    return _failures_table(list(results["peg"]) + list(results["strip"])
                           + list(results["sac"]["evaluations"]) + list(results["offset_sweep"])
                           + peg_sac_rows(results) + [results["auto_basis"]["result"]])


def _failures_table(conds: Sequence[Mapping[str, Any]]) -> str:
    """One line per condition (each once): its rate, failures, robot errors before and after
    the task was done, and successes whose episode ended early."""
    seen, lines = set(), [("| task | DMP basis | method | offset | trials | success | failures "
                           "| robot errors before / after the task was done "
                           "| successes that ended early |"),
                          "|---|---:|---|---:|---:|---:|---|---:|---|"]
    for r in conds:
        key = (r["condition"], r["dmp_id"], r["policy_id"])
        if key in seen:
            continue
        seen.add(key)
        fails = "; ".join(f"{k}: {v}" for k, v in r["failures"].items()) or "none"
        early = "; ".join(f"{k}: {v}" for k, v in r.get("successes_not_completed", {}).items())
        lines.append(f"| {r['task']} | {r['n_basis']:,} | {r['method']} | "
                     f"{1e3 * r['offset_y']:g} mm | {r['n']} | {pct(r['success_rate'])} | "
                     f"{fails} | {errors_split(r)} | {early or 'none'} |")
    return "\n".join(lines)


SPECTRA_CAPTION = ("Their spectra: what of the demonstration's tremor, vibration and contact "
                   "transients each basis count passes on as F_d")
LEARNING_CURVE_CAPTION = ("SAC learning curve: return per episode against training steps, "
                          "and success")


def errors_split(row: Mapping[str, Any]) -> str:
    """``"before / after"``: a row's robot errors before and after the task was done (the
    peg inserted, the strip seated and on it), ``"-"`` for a row stored without the split,
    and how many of its errors were stored without ``task_done`` (earlier episodes)."""
    if "errors_before_task" not in row:
        return "-"
    text = f"{row['errors_before_task']} / {row['errors_after_task']}"
    unknown = row.get("errors_task_unknown", 0)
    return f"{text} ({unknown} stored without task_done)" if unknown else text


def figure(results: Mapping[str, Any], name: str, caption: str) -> str:
    path = results.get("figures", {}).get(name)
    return f"![{caption}]({path})\n\n*{caption}*" if path else f"*({caption}: not drawn)*"


def sweep_section(results: Mapping[str, Any]) -> str:
    rows = results["offset_sweep"]
    return method_table(rows, sorted({r["offset_y"] for r in rows}),
                         lambda r: pct(r["success_rate"]))


def _validation(sac: Mapping[str, Any]) -> str:
    """How the evaluated checkpoint was chosen: its validation counts beside every other's."""
    rows = sac.get("validation") or []
    if not rows:
        return ", the last one: no validation trials"
    every = ", ".join(f"{r['step']:,}: {r['successes']}/{r['n']}" for r in rows)
    return (f", chosen on validation trials of seed {sac['validation_seed']}, the most "
            f"successful, the latest of equals; per checkpoint step {every}")


def _search_line(kind: str, search: Mapping[str, Any], task: str, which: str) -> str:
    """A search's choice, then its grid and tie rule (:func:`.baselines.search_rules`)."""
    from contact_skills.experiments.baselines import search_rules

    best = search["cells"][search["best"]]
    return (f"- {kind}: **{search['label']}**, {best['successes']}/{best['n']} validation trials "
            f"(seed {search['validation_seed']}; {len(search['cells'])} candidates, the best "
            f"{max(c['successes'] for c in search['cells'])}/{best['n']}, the worst "
            f"{min(c['successes'] for c in search['cells'])}/{best['n']}). "
            + search_rules(search, task, which))


def baselines_section(results: Mapping[str, Any]) -> str:
    base = results.get("baselines") or {}
    if not base:
        return "*(not run: no validation trials)*"
    parts = []
    demos = results["settings"].get("baseline_demos")
    where = ("every demonstration" if demos is None else
             f"the first {demos} demonstration(s) only (SAC's and the paper's rows pool every "
             "demonstration: a smoke comparison)")
    for task, b in base.items():
        rows = list(b["rows"])
        rows += (list(results["offset_sweep"]) if task == "adhesive-strip"
                 else peg_sac_rows(results))
        offsets = sorted({r["offset_y"] for r in b["rows"]})
        cell = {(r["method"], r["offset_y"]): r for r in rows}
        searched = [m for m in dict.fromkeys(r["method"] for r in b["rows"])
                    if m.startswith(("best constant", "schedule"))]
        parts.append(
            f"#### {task} ({b['n_basis']:,} basis functions)\n\n"
            "Chosen on validation trials of the first demonstration, then run on the test "
            f"trials of {where}:\n\n"
            + _search_line("best constant", b["searches"]["constant"], task, "constant") + "\n"
            + _search_line("best threshold schedule", b["searches"]["schedule"], task,
                           "schedule") + "\n\n"
            + method_table(rows, offsets, _ours) + "\n\n"
            + baseline_verdict(task, cell, searched, offsets))
    return "\n\n".join(parts)


def _auto(results: Mapping[str, Any]) -> str:
    a = results["auto_basis"]
    peg = {r["n_basis"]: r for r in results["peg"]}
    lines = [("| basis | pos RMSE [mm] | F RMSE [N] | score | check, F_ext = 0 | "
              "check, F_ext = demonstrated | success at (600, 13) |"),
             "|---:|---:|---:|---:|---|---|---|"]
    for g in a["grid"]:
        n = g["n_basis"]
        run = a["result"] if n == a["picked"] else peg.get(n)
        checks = [g["checks"][k] for k in ("free space", "demonstrated F_ext")]
        marks = ["pass" if c["ok"] else _short(c) for c in checks]
        pick = " **(picked)**" if n == a["picked"] else ""
        lines.append(f"| {n:,}{pick} | {1e3 * g['position_rmse']:.3g} | {g['force_rmse']:.3g} | "
                     f"{g['score']:.3g} | {marks[0]} | {marks[1]} | "
                     f"{_ours(run) if run else '-'} |")
    how = ("the best-scoring count whose check passes under both assumptions" if a["any_passing"]
           else "no count passes both checks, so the one with the fewest predicted violations")
    return (f"Picked: **{a['picked']:,}** basis functions ({how}; FCI limits at "
            f"{a['margin']:.0%}).\n\n" + "\n".join(lines))


def _short(check: Mapping[str, Any]) -> str:
    t, name, _, _ = check["violations"][0]
    name = name.replace("cartesian_motion_generator_", "").replace("cartesian_", "")
    return f"{name} at {t:.2f} s ({len(check['violations'])}x)"


def _checks(results: Mapping[str, Any]) -> str:
    lines = []
    fc = results.get("figure_check")
    if fc:
        lines.append(f"- peg, {fc['n_basis']:,} basis at (600, 13): {fc['verdict']}")
    for m, c in results.get("strip_checks", {}).items():
        lines.append(f"- strip, {m}: {c['verdict']}")
    return "\n".join(lines)


def _tensorboard(runs: Sequence[Mapping[str, Any]]) -> str:
    """Where the SAC runs' TensorBoard logs are (each run's folder, ``runs/<run>/tensorboard``),
    or why there are none."""
    logs = [r.get("tensorboard") for r in runs]
    if logs and all(logs):
        where = ", ".join(f"`{Path(*Path(p).parts[-3:])}`" for p in logs)
        return ("- TensorBoard: each training's scalars and its checkpoints' validation successes "
                f"in {where} (`tensorboard --logdir runs`).")
    return ("- TensorBoard: not written (the tensorboard package was not installed: "
            "pip install -e \".[viz]\").")


def _settings(results: Mapping[str, Any]) -> str:
    s = results["settings"]
    beyond = [f"SAC's {len(s['sac_seeds'])} training seeds (the paper trained once)"
              ] if len(s["sac_seeds"]) > 1 else []
    beyond += ["SAC on peg-in-hole"] if s.get("sac_peg") else []
    mode = ("**smoke run** (quick mode): smaller counts than the paper's (its 100 trials per "
            "condition and 40,000 SAC steps); rates carry wide intervals" if s["quick"]
            else "the paper's counts (one demonstration, 100 trials per condition) and nothing "
            "beyond" + (", except " + " and ".join(beyond) if beyond else ", one SAC training")
            if s.get("paper")
            else "full mode: the paper's counts per demonstration and training seed, over "
            "several of each")
    sac = results["sac"]
    t = results.get("timings", {})
    cutoff = "off" if s["wrench_cutoff"] is None else f"{s['wrench_cutoff']:g} Hz"
    peg_counts = ", ".join(f"{n:,}" for n in s["peg_basis"])
    offsets = ", ".join(f"{1e3 * o:g}" for o in s["sweep_offsets"])
    lines = [
        f"- Mode: {mode}.",
        (f"- Trials per condition: {s['trials']}; trial seed {s['seed']} for every evaluated "
         "condition (trial i has the same fixture, friction, start error and sensor noise in "
         "every condition)."),
        (f"- Teacher seeds {', '.join(map(str, s['demo_seeds']))} (each row pools their trials; "
         f"'demos' gives the range of the per-demonstration rates); DMPs: peg {peg_counts} basis "
         f"functions, strip {s['strip_basis']:,}."),
        (f"- SAC: {s['sac_steps']:,} environment steps per training seed, on the DMP of teacher "
         f"seed {sac.get('train_demo_seed', s['demo_seeds'][0])}; each seed trains on trials of "
         "its own seed (held out from evaluation) and is evaluated deterministically on every "
         "demonstration's DMP. " + " ".join(
             f"Seed {run['train_seed']}: {run['episodes']} training episodes, run "
             f"{run['run_id']}, checkpoint {run['checkpoint_id']} (step {run['steps']:,}"
             f"{_validation(run)})." for run in sac.get("runs", [sac]))),
        _tensorboard(sac.get("runs", [sac])),
        f"- Offset sweep: {offsets} mm along base +y.",
        f"- Wrench low-pass before the admittance controller: {cutoff}.",
        f"- Worker processes: {results.get('workers', 1)}.",
    ]
    if t and not results.get("cpu"):  # a run from before CPU-seconds were kept
        lines.append("- Wall time: " + ", ".join(f"{k} {v:.0f} s" for k, v in t.items()) + ".")
    return "\n".join(lines)


def _timings(results: Mapping[str, Any]) -> str:
    """Per stage: wall seconds of this run, CPU-seconds spent (this process and the workers'
    jobs), how much of it ran as executor jobs (the part more cores share) and the predicted wall
    time on a few core counts (:meth:`contact_skills.runtime.executor.CpuUse.predict`)."""
    cpu, wall = results.get("cpu") or {}, results.get("timings", {})
    if not cpu:
        return "*Not measured.*"
    cores = list(next(iter(cpu.values()))["predicted"])
    lines = ["| stage | wall s | CPU s | in jobs | jobs | reused CPU s | reused jobs | "
             + " | ".join(f"on {n} core{'s' * (n != '1')}" for n in cores) + " |",
             "| --- " * (7 + len(cores)) + "|"]
    unknown = 0
    for name, c in cpu.items():
        if name != "total":
            unknown += c.get("unknown_jobs", 0)
        lines.append(f"| {name} | {wall.get(name, float('nan')):.0f} | {c['cpu_seconds']:.0f} | "
                     f"{c['job_seconds']:.0f} | {c['jobs']} | {c.get('reused_seconds', 0):.0f} | "
                     f"{_reused_jobs(c)} | "
                     + " | ".join(f"{c['predicted'][n]:.0f}" for n in cores) + " |")
    gap = ("" if not unknown else
           f" {unknown} reused trials or trainings were stored before their CPU-seconds were "
           "kept: the predictions leave them out and are short by their cost.")
    return ("Wall seconds of this run with its executor "
            f"({results.get('workers', 1)} worker(s)), the CPU-seconds each stage spent (this "
            "process and the jobs' own CPU time in the workers), the part spent in executor jobs "
            "(trials, demonstrations: what more cores share), the CPU-seconds stored with the "
            "trials this run took from the store instead of running them (an earlier "
            "invocation ran them), and the wall seconds predicted for the stage from scratch on "
            "N cores: the rest serial, the jobs run now and the reused ones shared out evenly "
            "but no sooner than the longest (workers' start-up and waits between dependent "
            "batches are left out, so these are lower estimates). The SAC training runs in a "
            "process of its own beside the stages from the DMPs to the SAC stage: serial on any "
            "number of cores; the total counts it as one more job. A training taken from the "
            "store or resumed counts the CPU-seconds stored with its run as reused." + gap
            + "\n\n" + "\n".join(lines))


def _reused_jobs(c: Mapping[str, Any]) -> str:
    """A time-table cell: the reused jobs, with how many of them had no stored CPU-seconds."""
    n, unknown = c.get("reused_jobs", 0), c.get("unknown_jobs", 0)
    return f"{n} ({unknown} without)" if unknown else str(n)


def _masses(results: Mapping[str, Any]) -> str:
    masses = results.get("apparent_mass")
    if not masses:
        return "*Not computed.*"
    lines = ["| task | model | x [kg] | y [kg] | z [kg] |", "|---|---|---:|---:|---:|"]
    for task, by in masses.items():
        for which, m in by.items():
            lines.append(f"| {task} | {which} | {m['x']:.2f} | {m['y']:.2f} | {m['z']:.2f} |")
    return ("The mass a first contact at the TCP meets, at each task's start pose "
            "(1 / (u^T J M^-1 J^T u)). The simulated arm is rigid, so its impacts meet the mass "
            "with the rotors' reflected inertia; a real Panda's harmonic drives let the links "
            "move before the rotors follow, which at impact time scales leaves the links' mass. "
            "The ratio of the two rows bounds how much the rigid model overstates an impact's "
            "momentum along each axis; joint elasticity is not modelled.\n\n" + "\n".join(lines))


def knob_value(v: Any) -> str:
    """A knob's value as the tables and figures print it: ``off`` for ``None``, floats short."""
    if v is None:
        return "off"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _claims(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[Any, bool]]:
    """For each knob value: whether the paper's first two claims hold in the sensitivity cells.

    - ``"basis"``: more basis functions lower the peg's success (the rate at the fewest basis
      functions is above the rate at the most, and it never rises with the count);
    - ``"low fails"``: low stiffness fails the strip (at most 10 % and below high's rate).
    """
    out: dict[str, dict[Any, bool]] = {"basis": {}, "low fails": {}}
    by: dict[tuple[str, Any], dict[str, float]] = {}
    order: dict[tuple[str, Any], None] = {}
    for r in rows:
        key = (r["knob"], knob_value(r["value"]))
        order[key] = None
        by.setdefault(key, {})[r["label"]] = r["success_rate"]
    for key in order:
        cells = by[key]
        peg = [v for k, v in sorted(((k, v) for k, v in cells.items() if "basis" in k),
                                    key=lambda kv: int(kv[0].split()[0].replace(",", "")))]
        if len(peg) >= 2:
            out["basis"][key] = peg[0] > peg[-1] and all(a >= b for a, b in pairwise(peg))
        if "low" in cells and "high" in cells:
            out["low fails"][key] = cells["low"] <= 0.1 and cells["low"] < cells["high"]
    return out


def sensitivity_section(results: Mapping[str, Any]) -> str:
    rows = results.get("sensitivity") or []
    if not rows:
        return "*Not run (sensitivity_trials = 0).*"
    knobs = {k["key"]: k for k in results.get("knobs", [])}
    labels = list(dict.fromkeys(r["label"] for r in rows))
    lines = ["| knob | value | " + " | ".join(labels) + " |",
             "|---|---|" + "---:|" * len(labels)]
    cells = {(r["knob"], knob_value(r["value"]), r["label"]): r for r in rows}
    for key in dict.fromkeys(r["knob"] for r in rows):
        for v in dict.fromkeys(knob_value(r["value"]) for r in rows if r["knob"] == key):
            chosen = v == knob_value(knobs.get(key, {}).get("chosen"))
            vals = [pct(cells[(key, v, m)]["success_rate"]) if (key, v, m) in cells else "-"
                    for m in labels]
            lines.append(f"| {key} | {v}{' (chosen)' if chosen else ''} | " + " | ".join(vals)
                         + " |")
    n = rows[0]["n"]
    claims = _claims(rows)
    text = [f"{n} trials per cell, first demonstration, every other knob at its chosen value.",
            "", "\n".join(lines), ""]
    words = {"basis": "More basis functions lower the peg's success (Table I, left)",
             "low fails": "Low stiffness fails the strip (Table I, middle)"}
    for claim, held in claims.items():
        if not held:
            continue
        yes = [f"{k}={v}" for (k, v), h in held.items() if h]
        no = [f"{k}={v}" for (k, v), h in held.items() if not h]
        text.append(f"- {words[claim]}: holds in {len(yes)} of {len(held)} settings"
                    + (f"; not at {', '.join(no)}" if no else "") + ".")
    text.append("- SAC is the most robust to the 1 mm offset (Table I, right): not swept here "
                "(a policy is trained for one setting); see the table and the offset sweep.")
    for key, k in knobs.items():
        text.append(f"- `{key}`: {k['label']}; chosen {knob_value(k['chosen'])} ({k['source']}).")
    return "\n".join(text)


def cell_failures(rows: Sequence[Mapping[str, Any]]) -> str:
    """The sensitivity cells that lost a trial: knob and value, method, rate, failures and the
    robot errors before / after the task was done."""
    header = ("| knob | value | method | trials | success | failures | robot errors before / "
              "after the task was done |")
    lines = [header, "|---|---|---|---:|---:|---|---:|"]
    for r in rows:
        if r["successes"] < r["n"]:
            fails = "; ".join(f"{k}: {v}" for k, v in r["failures"].items())
            lines.append(f"| {r['knob']} | {knob_value(r['value'])} | {r['label']} | {r['n']} | "
                         f"{pct(r['success_rate'])} | {fails} | {errors_split(r)} |")
    return "\n".join(lines) if len(lines) > 2 else "*None.*"


def _claim_text(c: tuple[Paired, Any, Any] | None, p_adj: float | None) -> str:
    """One claim's comparison: the difference trial by trial with its interval, the sign test
    with its Holm-adjusted p, and the verdict (:func:`~.statistics.verdict`)."""
    if c is None or p_adj is None:
        return NOT_JUDGED
    pair = c[0]
    return (f"{points(pair)}; the first ahead on {pair.a_ahead} trials, "
            f"the second on {pair.b_ahead}, of {pair.trials}: sign test p = {pair.p:.2g}, Holm "
            f"{p_adj:.2g}: **{verdict(pair.low, pair.high, p_adj)}**")


def _fidelity_claims(results: Mapping[str, Any]) -> str:
    """The paper's claims that fixed-stiffness rows can test, each as one row against another
    trial by trial (:func:`~.comparisons.compare`: the rows run the same trials, the same
    variation on trial i), Holm-adjusted over all of them (:func:`~.comparisons.family`)."""
    strip = {(r["method"], r["offset_y"]): r for r in results["strip"]}
    peg = {r["n_basis"]: r for r in results["peg"]}
    claims = []  # (sentence, first row, second row)
    if peg:
        claims.append((f"More basis functions, more errors: {max(peg):,} basis functions "
                       f"against {min(peg):,}", peg[max(peg)], peg[min(peg)]))
    for off in (0.0, 0.001):
        for a, b in (("middle", "low"), ("high", "middle")):
            if (a, off) in strip and (b, off) in strip:
                claims.append((f"Success rises with stiffness, {1e3 * off:g} mm: {a} against "
                               f"{b}", strip[(a, off)], strip[(b, off)]))
    for m in ("low", "middle", "high"):
        if (m, 0.0) in strip and (m, 0.001) in strip:
            claims.append((f"The 1 mm offset lowers success, {m}: 1 mm against 0 mm",
                           strip[(m, 0.001)], strip[(m, 0.0)]))
    pairs = [compare(a, b) for _, a, b in claims]
    lines = [f"- {text}: {_claim_text(c, p)}."
             for (text, *_), c, p in zip(claims, pairs, family(pairs), strict=True)]
    note = (f"Each claim is the first row minus the second, trial by trial (each trial once; "
            f"95 % bootstrap interval over the trials, exact sign test), Holm-adjusted over "
            f"these {len(claims)} claims; a verdict other than level needs the interval to "
            f"exclude zero and the adjusted p to be at most {ALPHA:g}.")
    return "\n".join([*lines, "", note])


def stage_times(results: Mapping[str, Any]) -> str:
    """A study's stages, one line each: wall minutes and, where the results carry them
    (:func:`~.accounting.stage_timer`), CPU-minutes here and in the workers."""
    cpu = results.get("cpu") or {}

    def line(name: str, seconds: float) -> str:
        spent = cpu.get(name, {}).get("cpu_seconds")
        return (f"- {name}: {seconds / 60:.1f} min"
                + ("" if spent is None else f", {spent / 60:.1f} CPU-min"))

    return "\n".join(line(k, v) for k, v in results["timings"].items())


def write_fidelity_report(results: Mapping[str, Any], out_dir: str | Path) -> Path:
    """Write ``out_dir/report.md`` from a :func:`contact_skills.experiments.studies.task_fidelity`
    results dictionary: Table I's fixed-stiffness rows against the paper's, each row's failures and
    robot errors before and after the task was done, the sensitivity cells and the figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    view = {**results, "sac": {"evaluations": []}}
    n, demos = results["settings"]["trials"], results["settings"]["demo_seeds"]
    text = f"""# Task fidelity: Table I's fixed-stiffness rows and the task knobs

Regenerate: `contact-skills study task-fidelity --trials {n} --demos {",".join(map(str, demos))}`
(its own store, `study.db` in the output folder, unless `--db` names another).

{provenance_line(results.get("provenance"))}

{n} test trials (seed {results["settings"]["seed"]}) on each of {len(demos)} demonstrations
(teacher seeds {", ".join(map(str, demos))}) per row: success rate (successes/trials; 95 % Wilson
interval; the spread of the per-demonstration rates). SAC is not part of this study.

{_table(view)}

## The paper's claims in these rows

{_fidelity_claims(results)}

## Failures per condition

A trial that ends in a robot error fails (`error_is_failure`); the errors are split by whether
the task was already done when the robot stopped (the peg inserted; the strip seated, on it).

{_failures_table(list(results["peg"]) + list(results["strip"]))}

## Sensitivity of the task knobs

{sensitivity_section(results)}

{figure(results, "sensitivity", "Success per knob value and method (first demonstration)")}

Every cell with a failure, and its robot errors before and after the task was done:

{cell_failures(results["sensitivity"])}

## The demonstration's force content (paper Fig. 5)

{figure(results, "peg_forces", "Force in x and z: demonstration and DMP force references")}

{figure(results, "peg_force_spectra", SPECTRA_CAPTION)}

## Time per stage

{stage_times(results)}
"""
    path = out / "report.md"
    path.write_text(text)
    return path


def write_report(results: Mapping[str, Any], out_dir: str | Path) -> Path:
    """Write ``out_dir/report.md`` from a :func:`~contact_skills.experiments.reproduction.reproduce`
    results dictionary; figure paths in ``results["figures"]`` are relative to ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text = "\n\n".join([_opening(results), _paper_figures(results), _beyond_paper(results),
                        _closing(results)])
    path = out / "report.md"
    path.write_text(text)
    return path


def _opening(results: Mapping[str, Any]) -> str:
    """The report's title, Table I with the summary of how it compares, and the failures."""
    quick = results["settings"]["quick"]
    title = "# Reproduction of Table I" + (" (smoke run: quick mode, smaller counts)"
                                           if quick else "")
    command = reproduce_command(results["settings"])
    regenerate = (f"Regenerate: `{command}` (on a fresh store, or on this run's, which it "
                  "reuses)" if command else
                  "Regenerate: no command line gives these settings (a run from Python with "
                  "other overrides; `results.json` holds them)")
    return f"""{title}

{regenerate}

{provenance_line(results.get("provenance"))}

Chang, Haninger et al., *Impedance Adaptation by Reinforcement Learning with Contact Dynamic
Movement Primitives*, on the simulated Panda. Ours: success rate (successes/trials; 95 % Wilson
interval; for SAC of several training seeds, each seed's rate, their mean and IQM with a bootstrap
interval over the seeds instead).

{_table(results)}

{summary_paragraph(results)}

## Failures per condition

{_failures(results)}

{failure_section(results)}

### Videos

{videos_section(results)}"""


def videos_section(results: Mapping[str, Any]) -> str:
    """The Videos subsection: per Table I cell, links to its success's and its failure's video
    (``results["videos"]``, of :func:`~contact_skills.experiments.trial_videos.
    render_trial_videos`) with the episode's id, or why there is none."""
    v = results.get("videos")
    if not v:
        return "*No videos in these results (written before reproduce rendered any).*"
    w, h = v["size"]
    head = (f"Per cell of Table I, {v['rule']}, each re-run from the store (its record checked "
            f"against the stored one) and rendered at {w}x{h} pixels, {v['fps']:g} frames per "
            "second of trial time (`contact-skills video --episode ID` renders any other).")
    if v.get("skipped"):
        head += f" No video could be rendered here: {v['skipped']}"

    def link(entry: Mapping[str, Any], outcome: str) -> str:
        pick = entry[outcome]
        if pick is None:
            return f"no {outcome} among its {entry['n']} trials"
        if pick.get("path"):
            return f"[episode {pick['episode_id']}, {outcome}]({pick['path']})"
        why = f": {pick['error']}" if pick.get("error") else ""
        return f"episode {pick['episode_id']}, {outcome}, not rendered{why}"

    rows = [f"| {e['label']} | {link(e, 'success')} | {link(e, 'failure')} |" for e in v["cells"]]
    if not rows:
        return head + "\n\nNo cell of Table I has been run yet."
    return "\n".join([head, "", "| cell | first success | first failure |", "|---|---|---|",
                       *rows])


def _paper_figures(results: Mapping[str, Any]) -> str:
    """The paper's figures, ours (Figs. 4-7)."""
    return f"""## Figures

### DMPs of the peg-in-hole demonstration (paper Figs. 4, 5)

{figure(results, "peg_paths", "TCP paths of the raw demonstration and its DMPs")}

{figure(results, "peg_forces", "Force in x and z: demonstration and DMP force references")}

{figure(results, "peg_force_spectra", SPECTRA_CAPTION)}

### SAC on the adhesive strip (paper Figs. 6, 7)

{figure(results, "learning_curve", LEARNING_CURVE_CAPTION)}

{figure(results, "sac_kpy", "K^p_y over time, original and 1 mm offset")}

{figure(results, "sac_force_error", "F_ext - F_d in y, original and 1 mm offset")}

{figure(results, "sac_kp_xyz", "K^p in x, y and z, original")}"""


def _beyond_paper(results: Mapping[str, Any]) -> str:
    """The sections beyond the paper: the offset sweep, the baselines, the ablation, the
    sensitivity, the apparent mass, the automatic basis count and the pre-flight checks."""
    return f"""## Beyond the paper

### Offset sweep

{sweep_section(results)}

{figure(results, "offset_sweep", "Success against the base-frame offset, per method")}

### How learned methods are compared

{METHOD}

### SAC against strong baselines

{baselines_section(results)}

### Ablation: what each training option buys

{ablation(results)}

### Sensitivity to the declared modelling choices

{sensitivity_section(results)}

{figure(results, "sensitivity", "Success per method against each knob's value")}

### Impacts: the apparent mass at the TCP

{_masses(results)}

### Automatic basis count (the paper's future work)

{_auto(results)}

{figure(results, "auto_basis", "Reproduction error and pre-flight verdict against the basis count")}

### Pre-flight checks

{_checks(results)}

{figure(results, "check", "Pre-flight check: commanded motion as a fraction of the FCI limits")}"""


def _closing(results: Mapping[str, Any]) -> str:
    """The run's settings and where its time went."""
    return f"""## Settings

{_settings(results)}

## Where the time went

{_timings(results)}
"""
