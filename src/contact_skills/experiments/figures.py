"""The report's figures, drawn from the store and the results of
:func:`~contact_skills.experiments.reproduction.reproduce` (:func:`write_figures`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.experiments.dmps import sac_dmp
from contact_skills.experiments.settings import PEG, STRIP, Settings
from contact_skills.storage.store import Store

__all__ = ["peg_force_figures", "write_figures"]


def _sac_pair(store: Store, sac: dict[str, Any]):
    """Records of one trial under SAC, original and offset: the first trial both succeed (else
    trial 0)."""
    from contact_skills.storage.persistence import load_record

    orig, off = (e["per_demo"][0]["episode_ids"] for e in sac["evaluations"])
    rows = [store.get_episode(i, with_arrays=False) for i in orig + off]
    ok = {(r.trial, r.offset > 0) for r in rows if r.success}
    n = min(len(orig), len(off))
    k = next((i for i in range(n) if (i, False) in ok and (i, True) in ok), 0)
    if n == 0:
        return None, None
    return load_record(store, orig[k]), load_record(store, off[k])


def peg_force_figures(demo, rollouts: dict[int, Any], fig_dir: Path) -> dict[str, Path]:
    """The peg demonstration's wrench against each DMP's ``F_d`` (``rollouts``: basis count ->
    rollout) and their spectra (paper Fig. 5): ``peg_forces`` and ``peg_force_spectra``."""
    from contact_skills.experiments import plots
    fits = {f"DMP, {n:,} basis": (r.t, r.wrenches) for n, r in rollouts.items()}
    t = demo.t - demo.t[0]
    return {"peg_forces": plots.plot_force_fits(t, demo.wrenches, fits,
                                                fig_dir / "peg_force_fits.png"),
            "peg_force_spectra": plots.plot_force_spectra(t, demo.wrenches, fits,
                                                          fig_dir / "peg_force_spectra.png")}


def write_figures(store: Store, results: dict[str, Any], settings: Settings, out: Path
                  ) -> dict[str, str]:
    """Every figure of the report, from the store; returns name -> path relative to ``out``."""
    from contact_skills.experiments import plots
    from contact_skills.runtime.check import check_dmp

    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Path] = {}
    peg = results["dmps"][PEG]
    demo = store.get_demonstration(peg["demo_id"])
    rollouts = {int(n): store.get_dmp(d["dmp_id"]).rollout(dt=1.0 / demo.sample_rate)
                for n, d in peg["dmps"].items()}
    figs["peg_paths"] = plots.plot_paths_3d(
        demo.positions, {f"DMP, {n:,} basis": r.positions for n, r in rollouts.items()},
        fig_dir / "peg_paths_3d.png")
    figs.update(peg_force_figures(demo, rollouts, fig_dir))
    sac = results["sac"]
    runs = sac.get("runs", [sac])
    if len(runs) > 1:
        figs["learning_curve"] = plots.plot_learning_curves(
            {r["train_seed"]: store.learning_curve(r["run_id"]) for r in runs},
            fig_dir / "sac_learning_curve.png")
    else:
        figs["learning_curve"] = plots.plot_learning_curve(store.learning_curve(sac["run_id"]),
                                                           fig_dir / "sac_learning_curve.png")
    rec_orig, rec_off = _sac_pair(store, sac)
    if rec_orig is not None:
        strip_dmp = store.get_dmp(sac_dmp(results["dmps"], settings, STRIP))
        F_d = strip_dmp.rollout(dt=1e-3).wrenches  # F_d depends on the phase only (eq. 19)
        records = {f"original (trial {rec_orig.meta['trial']})": rec_orig,
                   f"1 mm offset (trial {rec_off.meta['trial']})": rec_off}
        figs["sac_kpy"] = plots.plot_stiffness_y(records, fig_dir / "sac_kp_y.png")
        figs["sac_force_error"] = plots.plot_force_error_y(
            {k: (r.t, r.wrench[:, 1] - F_d[np.asarray(r.meta["cycles"]), 1])
             for k, r in records.items()},
            fig_dir / "sac_force_error_y.png")
        figs["sac_kp_xyz"] = plots.plot_stiffness_xyz(rec_orig, fig_dir / "sac_kp_xyz.png")
    strip_baselines = (results.get("baselines") or {}).get(STRIP, {}).get("rows", [])
    figs["offset_sweep"] = plots.plot_offset_sweep(results["offset_sweep"] + strip_baselines,
                                                   fig_dir / "offset_sweep.png")
    if results["sensitivity"]:
        figs["sensitivity"] = plots.plot_sensitivity(results["sensitivity"],
                                                     fig_dir / "sensitivity.png")
    auto = results["auto_basis"]
    figs["auto_basis"] = plots.plot_basis_choice(auto["grid"], auto["picked"],
                                                 fig_dir / "auto_basis.png")
    worst = str(max(int(n) for n in peg["dmps"]))
    from contact_skills.tasks import peg_in_hole

    check = check_dmp(store.get_dmp(peg["dmps"][worst]["dmp_id"]), PEG, peg_in_hole.STIFFNESS,
                      margin=settings.auto_margin, wrench_cutoff=settings.wrench_cutoff)
    figs["check"] = plots.plot_check(check, fig_dir / f"check_peg_{worst}.png")
    results["figure_check"] = {"n_basis": int(worst), **check.summary()}
    return {k: str(Path(v).relative_to(out)) for k, v in figs.items()}
