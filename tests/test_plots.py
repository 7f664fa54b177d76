"""Every figure function writes a non-empty PNG from synthetic data."""

import numpy as np
import pytest

from contact_skills.experiments import plots
from contact_skills.runtime.execution import EpisodeRecord, Outcome

PNG = b"\x89PNG"


def _record(n=500, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    K = np.tile([605.0] * 3 + [13.0] * 3, (n, 1)) + rng.normal(0, 10, (n, 6))
    return EpisodeRecord(t=t, p=np.zeros((n, 3)), q=np.tile([1.0, 0, 0, 0], (n, 1)),
                         wrench=rng.normal(0, 1, (n, 6)), K=K, p_c=np.zeros((n, 3)),
                         q_c=np.tile([1.0, 0, 0, 0], (n, 1)), outcome=Outcome.FINISHED,
                         meta={"success": True})


def _ok(path):
    assert path.exists() and path.stat().st_size > 1000
    assert path.read_bytes()[:4] == PNG
    return path


def test_demonstration_figures(tmp_path):
    t = np.linspace(0, 2, 2001)
    raw = np.column_stack([0.5 + 0.01 * t, 0.001 * np.sin(9 * t), 0.15 - 0.02 * t])
    fits = {"DMP, 100 basis": raw + 1e-4, "DMP, 1,000 basis": raw - 1e-4}
    _ok(plots.plot_paths_3d(raw, fits, tmp_path / "paths.png"))
    w = np.column_stack([np.sin(5 * t)] * 6)
    _ok(plots.plot_force_fits(t, w, {k: (t, w * 0.9) for k in fits}, tmp_path / "f.png"))
    _ok(plots.plot_force_spectra(t, w, {k: (t, w * 0.9) for k in fits}, tmp_path / "s.png"))


@pytest.mark.parametrize("episodes", [0, 1, 30])
def test_learning_curve(tmp_path, episodes):
    rng = np.random.default_rng(1)
    curve = {"step": np.cumsum(rng.integers(500, 700, episodes)),
             "ret": rng.normal(0, 50, episodes), "success": rng.random(episodes) < 0.5}
    _ok(plots.plot_learning_curve(curve, tmp_path / "curve.png"))


@pytest.mark.parametrize("episodes", [(0, 0), (30, 0), (30, 25)])
def test_learning_curves_across_seeds(tmp_path, episodes):
    rng = np.random.default_rng(2)
    curves = {seed: {"step": np.cumsum(rng.integers(500, 700, n)), "ret": rng.normal(0, 50, n),
                     "success": rng.random(n) < 0.5}
              for seed, n in zip((1, 11), episodes, strict=True)}
    _ok(plots.plot_learning_curves(curves, tmp_path / "curves.png"))


def test_sac_figures(tmp_path):
    recs = {"original": _record(), "1 mm offset": _record(400, seed=1)}
    _ok(plots.plot_stiffness_y(recs, tmp_path / "kpy.png"))
    _ok(plots.plot_force_error_y({k: (r.t, r.wrench[:, 1]) for k, r in recs.items()},
                                 tmp_path / "fe.png"))
    _ok(plots.plot_stiffness_xyz(recs["original"], tmp_path / "kxyz.png"))


@pytest.mark.parametrize("n", [6, 10])
def test_offset_sweep_at_all_or_nothing(tmp_path, n):
    """k = n and k = 0: the Wilson interval's ends miss 100 % and 0 % by a rounding error at
    some n (6 of 6: 0.9999999999999999), which must not make a negative error bar."""
    results = [{"method": m, "offset_y": o, "successes": k, "n": n}
               for m, k in (("low", 0), ("SAC", n)) for o in (0.0, 0.001)]
    _ok(plots.plot_offset_sweep(results, tmp_path / "sweep.png"))


def test_the_offset_sweep_draws_every_method(tmp_path, monkeypatch):
    """More methods than colours (the paper's three, SAC, its variants, the baselines): each
    its own line in the legend (the figure once had five colours and dropped the rest)."""
    drawn, save = {}, plots._save

    def keep(fig, path):
        drawn["labels"] = fig.axes[0].get_legend_handles_labels()[1]
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    methods = [f"method {i}" for i in range(len(plots.SWEEP_COLOURS) + 2)]
    results = [{"method": m, "offset_y": o, "successes": 5, "n": 10}
               for m in methods for o in (0.0, 0.001)]
    _ok(plots.plot_offset_sweep(results, tmp_path / "sweep.png"))
    assert drawn["labels"] == methods


def test_sweep_and_basis_figures(tmp_path):
    results = [{"method": m, "offset_y": o, "successes": k, "n": 10}
               for m, k0 in (("low", 0), ("high", 9), ("SAC", 10)) for o, k in
               ((0.0, k0), (0.001, max(k0 - 2, 0)), (0.002, max(k0 - 5, 0)))]
    _ok(plots.plot_offset_sweep(results, tmp_path / "sweep.png"))
    grid = [{"n_basis": n, "score": 1.0 / n, "ok": n < 5000} for n in (50, 500, 5000)]
    _ok(plots.plot_basis_choice(grid, 500, tmp_path / "basis.png"))


def test_a_learned_row_s_error_bar_is_its_interval_across_training_seeds(tmp_path, monkeypatch):
    """SAC of three seeds at 58, 67 and 74 % (300 trials): the bar spans the seeds' bootstrap
    interval, 58-74 % (the table's), not Wilson's over 300 trials as if one policy (61-71 %);
    a single policy keeps Wilson's."""
    bars = []
    monkeypatch.setattr(plots.plt.Axes, "errorbar",
                        lambda self, x, y, yerr, **kw: bars.append((y, yerr)))
    sac = {"method": "SAC", "offset_y": 0.001, "successes": 199, "n": 300,
           "per_train_seed": [{"success_rate": r} for r in (0.58, 0.67, 0.74)]}
    high = {"method": "high", "offset_y": 0.001, "successes": 80, "n": 100}
    plots.plot_offset_sweep([sac, high], tmp_path / "sweep.png")
    (y_sac, err_sac), (y_high, err_high) = bars
    np.testing.assert_allclose(y_sac - err_sac[0], [58.0], atol=1e-9)
    np.testing.assert_allclose(y_sac + err_sac[1], [74.0], atol=1e-9)
    np.testing.assert_allclose(y_high - err_high[0], [71.11708], atol=1e-4)  # Wilson, 80/100
