"""The paper's figures and this project's extra ones, drawn with matplotlib (Agg, no display).

Each function takes arrays or stored records and an output path, writes one PNG (150 dpi, sized
for a laptop screen) and returns the path. Units are SI throughout and on every axis: time in s,
position in mm where the scale is millimetres, force in N, stiffness in N/m.

- :func:`plot_paths_3d`: 3-D paths of the raw demonstration and its DMPs (paper Fig. 4);
- :func:`plot_force_fits`: demonstrated force against the DMPs' force references (Fig. 5);
- :func:`plot_learning_curve`: SAC return per episode against training steps (Fig. 6);
- :func:`plot_stiffness_y`, :func:`plot_force_error_y`, :func:`plot_stiffness_xyz`: the trained
  SAC on the strip (Fig. 7 a-c);
- :func:`plot_episodes` (:func:`episode_figure`): ``F_ext`` against ``F_d`` and ``K^p`` per axis
  over time for any stored episodes, overlaid and aligned at :func:`first_contact` (the layout of
  Figs. 6-8);
- :func:`plot_offset_sweep`, :func:`plot_basis_choice`, :func:`plot_check`: beyond the paper.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike

from contact_skills.experiments.comparisons import row_interval
from contact_skills.experiments.report import knob_value
from contact_skills.storage.persistence import CONTACT_FORCE

__all__ = [
    "CONTACT_BASELINE",
    "DPI",
    "episode_figure",
    "first_contact",
    "plot_basis_choice",
    "plot_check",
    "plot_episodes",
    "plot_force_error_y",
    "plot_force_fits",
    "plot_force_spectra",
    "plot_learning_curve",
    "plot_learning_curves",
    "plot_offset_sweep",
    "plot_paths_3d",
    "plot_sensitivity",
    "plot_stiffness_xyz",
    "plot_stiffness_y",
]

DPI = 150
RAW = {"color": "tab:blue", "lw": 1.0, "label": "raw demonstration"}
_FIT_COLORS = ("tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
_WRENCH_NAMES = ("$F_x$", "$F_y$", "$F_z$", "$M_x$", "$M_y$", "$M_z$")


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_paths_3d(raw_positions: ArrayLike, fits: Mapping[str, ArrayLike], path: str | Path,
                  dt: float = 1e-3) -> Path:
    """TCP paths (mm, base frame) of the raw demonstration and each fit (label -> (T, 3)
    sampled every ``dt`` s): in 3-D at equal scale on all axes (paper Fig. 4), and the horizontal
    deviation from the start over time, where the fits' smoothing of the hand's tremor shows."""
    raw = 1e3 * np.asarray(raw_positions, float)
    fig = plt.figure(figsize=(12.0, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(*raw.T, **RAW)
    for (label, p), c in zip(fits.items(), _FIT_COLORS, strict=False):
        ax.plot(*(1e3 * np.asarray(p, float)).T, color=c, lw=1.0, ls="--", label=label)
    mid = (raw.max(axis=0) + raw.min(axis=0)) / 2
    half = max(5.0, float(np.ptp(raw, axis=0).max()) / 2)
    for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, strict=True):
        setter(m - half, m + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.set_title("TCP path, equal scale (base frame)", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    axs = [fig.add_subplot(2, 2, 2), fig.add_subplot(2, 2, 4)]
    for i, a in enumerate(axs):
        a.plot(np.arange(len(raw)) * dt, raw[:, i] - raw[0, i], **RAW)
        for (label, p), c in zip(fits.items(), _FIT_COLORS, strict=False):
            p = 1e3 * np.asarray(p, float)
            a.plot(np.arange(len(p)) * dt, p[:, i] - raw[0, i], color=c, lw=0.9, label=label)
        a.set_ylabel(f"{'xy'[i]} - {'xy'[i]}$_0$ [mm]")
        a.grid(alpha=0.3)
    axs[0].set_title("horizontal deviation from the start", fontsize=10)
    axs[1].set_xlabel("time [s]")
    return _save(fig, path)


def plot_force_fits(t_raw: ArrayLike, raw_wrench: ArrayLike,
                    fits: Mapping[str, tuple[ArrayLike, ArrayLike]], path: str | Path,
                    axes: Sequence[int] = (0, 2)) -> Path:
    """Demonstrated wrench against each DMP's ``F_d`` (label -> (t, (T, 6))), one panel per
    wrench component in ``axes`` (default ``F_x`` and ``F_z``), TCP frame."""
    raw = np.asarray(raw_wrench, float)
    fig, axs = plt.subplots(len(axes), 1, figsize=(9.0, 2.8 * len(axes)), sharex=True,
                            squeeze=False)
    for ax, i in zip(axs[:, 0], axes, strict=True):
        ax.plot(t_raw, raw[:, i], **RAW)
        for (label, (t, w)), c in zip(fits.items(), _FIT_COLORS, strict=False):
            ax.plot(t, np.asarray(w, float)[:, i], color=c, lw=0.9, label=label)
        ax.set_ylabel(f"{_WRENCH_NAMES[i]} [{'N' if i < 3 else 'Nm'}]")
        ax.grid(alpha=0.3)
    axs[0, 0].set_title("Force: demonstration and DMP force references (TCP frame)")
    axs[0, 0].legend(loc="best", fontsize=8)
    axs[-1, 0].set_xlabel("time [s]")
    return _save(fig, path)


def plot_force_spectra(t_raw: ArrayLike, raw_wrench: ArrayLike,
                       fits: Mapping[str, tuple[ArrayLike, ArrayLike]], path: str | Path,
                       axes: Sequence[int] = (0, 2)) -> Path:
    """Amplitude spectra of the demonstrated wrench at the sensor and of each DMP's ``F_d``
    (the inputs of :func:`plot_force_fits`): what of the demonstration's high-frequency content
    (tremor, vibration, contact transients) each basis count passes on to the controller as a
    force reference. Welch's estimate (``scipy.signal.welch``, 1 s Hann windows, half overlap)
    of the mean-removed signal, shown as an RMS amplitude per ``sqrt(Hz)``."""
    from scipy.signal import welch

    def spectrum(t, w, i):
        t, w = np.asarray(t, float), np.asarray(w, float)[:, i]
        fs = 1.0 / float(np.median(np.diff(t)))
        f, pxx = welch(w - w.mean(), fs=fs, nperseg=min(len(w), round(fs)))
        return f[1:], np.sqrt(pxx[1:])

    fig, axs = plt.subplots(len(axes), 1, figsize=(9.0, 2.8 * len(axes)), sharex=True,
                            squeeze=False)
    for ax, i in zip(axs[:, 0], axes, strict=True):
        f, raw = spectrum(t_raw, raw_wrench, i)
        ax.loglog(f, raw, **RAW)
        for (label, (t, w)), c in zip(fits.items(), _FIT_COLORS, strict=False):
            ax.loglog(*spectrum(t, w, i), color=c, lw=0.9, label=label)
        ax.set_ylim(bottom=float(raw.min()) / 100)  # two decades below the sensor's noise floor
        ax.set_ylabel(f"{_WRENCH_NAMES[i]} [{'N' if i < 3 else 'Nm'}/$\\sqrt{{Hz}}$]")
        ax.grid(alpha=0.3, which="both")
    axs[0, 0].set_title("Force spectra: demonstration at the sensor and DMP force references")
    axs[0, 0].legend(loc="lower left", fontsize=8)
    axs[-1, 0].set_xlabel("frequency [Hz]")
    return _save(fig, path)


def plot_learning_curve(curve: Mapping[str, ArrayLike], path: str | Path,
                        window: int = 10) -> Path:
    """Return per episode (and its mean over the last ``window`` episodes) against training
    steps, with the success rate over the last ``window`` episodes on a second axis; ``curve`` has
    ``step``, ``ret`` and ``success``
    (:meth:`contact_skills.storage.store.Store.learning_curve`)."""
    step = np.asarray(curve["step"], float)
    ret = np.asarray(curve["ret"], float)
    ok = np.asarray(curve["success"], float)
    fig, ax = plt.subplots(figsize=(9.0, 4.0))
    if len(step) == 0:
        ax.text(0.5, 0.5, "no finished training episode", ha="center", transform=ax.transAxes)
    else:
        ax.plot(step, ret, ".", color="tab:blue", alpha=0.4, label="return of an episode")
        ax.plot(step, _trailing_mean(ret, window), color="tab:blue",
                label=f"mean of the last {window} episodes")
        ax2 = ax.twinx()
        ax2.plot(step, 100 * _trailing_mean(ok, window), color="tab:green",
                 label=f"success over the last {window} episodes")
        ax2.set_ylabel("success [%]", color="tab:green")
        ax2.set_ylim(-5, 105)
        lines = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
        ax.legend(lines, [h.get_label() for h in lines], loc="upper center", fontsize=8,
                  bbox_to_anchor=(0.5, -0.15), ncol=3)
    ax.set_xlabel("training steps")
    ax.set_ylabel(r"return $\sum r$")
    ax.set_title("SAC learning curve (adhesive strip)")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_learning_curves(curves: Mapping[str, Mapping[str, ArrayLike]], path: str | Path,
                         window: int = 10, points: int = 200) -> Path:
    """Learning curves of several training seeds (label -> curve as for
    :func:`plot_learning_curve`): each seed's trailing mean return (thin), their mean on a common
    step grid and the band between the lowest and highest seed (where every seed has reached the
    step); the trailing success rate's mean across seeds on a second axis."""
    fig, ax = plt.subplots(figsize=(9.0, 4.0))
    ax2 = ax.twinx()
    ends = [float(np.max(c["step"])) for c in curves.values() if len(c["step"])]
    if not ends:
        ax.text(0.5, 0.5, "no finished training episode", ha="center", transform=ax.transAxes)
    else:
        grid = np.linspace(0.0, min(ends), points)
        rets, oks = [], []
        for label, c in curves.items():
            step = np.asarray(c["step"], float)
            if not len(step):
                continue
            ret = _trailing_mean(np.asarray(c["ret"], float), window)
            ok = _trailing_mean(np.asarray(c["success"], float), window)
            ax.plot(step, ret, lw=0.7, alpha=0.5, label=f"seed {label}")
            rets.append(np.interp(grid, step, ret))
            oks.append(np.interp(grid, step, ok))
        rets, oks = np.array(rets), np.array(oks)
        ax.fill_between(grid, rets.min(axis=0), rets.max(axis=0), color="tab:blue", alpha=0.15,
                        label="band across seeds")
        ax.plot(grid, rets.mean(axis=0), color="tab:blue", lw=2.0,
                label=f"mean over seeds (last {window} episodes)")
        ax2.plot(grid, 100 * oks.mean(axis=0), color="tab:green", lw=2.0,
                 label=f"success over the last {window} episodes, mean over seeds")
        lines = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
        ax.legend(lines, [h.get_label() for h in lines], loc="upper center", fontsize=8,
                  bbox_to_anchor=(0.5, -0.15), ncol=3)
    ax2.set_ylabel("success [%]", color="tab:green")
    ax2.set_ylim(-5, 105)
    ax.set_xlabel("training steps")
    ax.set_ylabel(r"return $\sum r$")
    ax.set_title(f"SAC learning curves, {len(curves)} training seeds (adhesive strip)")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _trailing_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values up to each index (fewer at the start)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(i - window, 0)
    return (c[i] - c[lo]) / (i - lo)


def plot_stiffness_y(records: Mapping[str, Any], path: str | Path) -> Path:
    """``K^p_y`` over time for each labelled record (e.g. original and offset)."""
    fig, ax = plt.subplots(figsize=(9.0, 3.5))
    for (label, r), c in zip(records.items(), ("tab:blue", "tab:red"), strict=False):
        ax.plot(r.t, r.K[:, 1], color=c, lw=1.0, label=f"{label}: {_end(r)}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("$K^p_y$ [N/m]")
    ax.set_title("SAC stiffness along the strip ($y$, TCP frame)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _end(record) -> str:
    out = getattr(record.outcome, "value", record.outcome)
    ok = record.meta.get("success")
    return f"{out}{'' if ok is None else (', success' if ok else ', failed')}"


def plot_force_error_y(series: Mapping[str, tuple[ArrayLike, ArrayLike]],
                       path: str | Path) -> Path:
    """``F_ext - F_d`` in ``y`` (label -> (t, error in N))."""
    fig, ax = plt.subplots(figsize=(9.0, 3.5))
    for (label, (t, e)), c in zip(series.items(), ("tab:blue", "tab:red"), strict=False):
        ax.plot(t, e, color=c, lw=0.7, alpha=0.85, label=label)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("$F_{ext,y} - F_{d,y}$ [N]")
    ax.set_title("Force error along the strip ($y$, TCP frame; raw F/T reading)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_stiffness_xyz(record, path: str | Path) -> Path:
    """``K^p`` in ``x``, ``y``, ``z`` (TCP frame) over one record."""
    fig, ax = plt.subplots(figsize=(9.0, 3.5))
    for i, (name, c) in enumerate(zip("xyz", ("tab:blue", "tab:orange", "tab:green"), strict=True)):
        ax.plot(record.t, record.K[:, i], color=c, lw=1.0, label=f"$K^p_{name}$")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("$K^p$ [N/m]")
    ax.set_title(f"SAC stiffness per axis, original ({_end(record)}; x across, y along, z into "
                 "the strip)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


CONTACT_BASELINE = 0.1
"""Seconds at the start of an episode whose force is its free-space level (:func:`first_contact`):
the tool starts in free space, above the part (every task's start pose)."""


def first_contact(t: ArrayLike, wrench: ArrayLike, threshold: float = CONTACT_FORCE,
                  baseline: float = CONTACT_BASELINE) -> int | None:
    """Index of an episode's first contact: the first row whose force ``(F_x, F_y, F_z)`` differs
    from its free-space level by more than ``threshold`` (norm of the difference; default 1 N,
    :data:`contact_skills.storage.persistence.CONTACT_FORCE`, ten times the sensor's noise). The
    free-space level is the per-axis median of the force over the rows of the episode's first
    ``baseline`` s (``t <= t[0] + baseline``; default 0.1 s), so a sensor's bias does not count as
    contact. ``None`` if the force never leaves it.

    The rows may be those of a compact episode
    (:func:`contact_skills.storage.persistence.load_record`): it keeps every cycle around the first
    contact, so the index found there is the full record's cycle of first contact whenever the bias
    is below the threshold.
    """
    t = np.asarray(t, float)
    f = np.asarray(wrench, float)[:, :3]
    if len(t) == 0:
        return None
    free = np.median(f[t <= t[0] + baseline], axis=0)
    above = np.flatnonzero(np.linalg.norm(f - free, axis=1) > threshold)
    return int(above[0]) if above.size else None


def episode_figure(episodes: Mapping[str, tuple[Any, ArrayLike]], align: bool | None = None,
                   threshold: float = CONTACT_FORCE):
    """``F_ext`` against ``F_d`` (top row) and ``K^p`` (bottom row) in ``x``, ``y``, ``z`` (TCP
    frame) over time, one colour per episode, the layout of the paper's Figs. 6-8; returns the
    matplotlib Figure (2 x 3 axes, titled ``$F_x$`` ... ``$K^p_z$``).

    ``episodes`` maps a label to ``(record, F_d)``: a record with ``t`` (n,), ``wrench`` (n, 6)
    and ``K`` (n, 6) (an :class:`~contact_skills.runtime.execution.EpisodeRecord`), and the DMP's
    wrench reference ``F_d`` (n, 6) at the same rows. With ``align`` (default: when there are
    several episodes) each episode's time is shifted so that its :func:`first_contact` (with
    ``threshold``) is at 0, as the paper aligns its trials; an episode without contact stays
    unshifted and says so in the legend. Every force axis has two lines per episode (``F_ext``
    solid, ``F_d`` dashed), every stiffness axis one, and each axis one dotted vertical line per
    first contact (a single one at 0 when aligned).
    """
    align = len(episodes) > 1 if align is None else bool(align)
    fig, axs = plt.subplots(2, 3, figsize=(13.0, 6.5), sharex=True)
    handles, contacts, touched = [], [], False
    for j, (label, (record, F_d)) in enumerate(episodes.items()):
        c = plt.cm.tab10(j % 10)
        t, w = np.asarray(record.t, float), np.asarray(record.wrench, float)
        K, F_d = np.asarray(record.K, float), np.asarray(F_d, float)
        k = first_contact(t, w, threshold)
        touched |= k is not None
        shift = t[k] if align and k is not None else 0.0
        if k is None:
            label += " (no contact" + (": not shifted)" if align else ")")
        elif not align:
            contacts.append(t[k])
        for i in range(3):
            axs[0, i].plot(t - shift, w[:, i], color=c, lw=0.8, alpha=0.8)
            axs[0, i].plot(t - shift, F_d[:, i], color=c, lw=1.0, ls="--")
            axs[1, i].plot(t - shift, K[:, i], color=c, lw=1.0)
        handles.append(Line2D([], [], color=c, lw=2.0, label=label))
    if align and touched:
        contacts = [0.0]
    for i, name in enumerate("xyz"):
        for ax in axs[:, i]:
            for tc in contacts:
                ax.axvline(tc, color="0.4", ls=":", lw=1.0)
            ax.grid(alpha=0.3)
        axs[0, i].set_title(f"$F_{name}$", fontsize=10)
        axs[1, i].set_title(f"$K^p_{name}$", fontsize=10)
        axs[1, i].set_xlabel("time since first contact [s]" if align else "time [s]")
    axs[0, 0].set_ylabel("force [N]")
    axs[1, 0].set_ylabel("$K^p$ [N/m]")
    style = [Line2D([], [], color="k", lw=0.8, label="$F_{ext}$ (measured)"),
             Line2D([], [], color="k", lw=1.0, ls="--", label="$F_d$ (DMP reference)"),
             Line2D([], [], color="0.4", ls=":", lw=1.0,
                    label=f"first contact ($|F - F_{{free}}| > {threshold:g}$ N)")]
    fig.legend(handles=handles + style, loc="lower center", ncol=3, fontsize=8)
    what = "Episode" if len(episodes) == 1 else "Episodes"
    fig.suptitle(f"{what}: $F_{{ext}}$ against $F_d$ and $K^p$ per axis (TCP frame)"
                 + (", aligned at first contact" if align else ""), fontsize=11)
    rows = math.ceil((len(handles) + 3) / 3)  # of the legend, below the axes
    fig.tight_layout(rect=(0, 0.03 + 0.035 * rows, 1, 0.96))
    return fig


def plot_episodes(episodes: Mapping[str, tuple[Any, ArrayLike]], path: str | Path,
                  align: bool | None = None, threshold: float = CONTACT_FORCE) -> Path:
    """:func:`episode_figure` written to ``path``."""
    return _save(episode_figure(episodes, align, threshold), path)


SWEEP_COLOURS = ("tab:gray", "tab:orange", "tab:red", "tab:blue", "tab:green", "tab:purple",
                 "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
"""The offset sweep's colours in the order of its methods (the paper's three and SAC first);
more methods than colours change the marker."""


def plot_offset_sweep(results: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Success rate (%) against the base-frame offset (mm) per method, with the 95 % interval
    each row's table cell shows (:func:`~.comparisons.row_interval`: across training seeds for a
    learned row of several, Wilson's for one policy); ``results`` are condition summaries
    (``method``, ``offset_y``, ``successes``, ``n``, and a learned row's ``per_train_seed``)."""
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    methods = list(dict.fromkeys(r["method"] for r in results))
    for j, m in enumerate(methods):
        c, marker = SWEEP_COLOURS[j % len(SWEEP_COLOURS)], "os^D"[j // len(SWEEP_COLOURS) % 4]
        rs = sorted((r for r in results if r["method"] == m), key=lambda r: r["offset_y"])
        x = np.array([1e3 * r["offset_y"] for r in rs]) + 0.03 * (j - len(methods) / 2)
        y = np.array([100 * r["successes"] / max(r["n"], 1) for r in rs])
        ci = np.array([row_interval(r) for r in rs]) * 100
        # the interval's ends can miss 0 or 100 % by a rounding error at k = 0 or k = n
        yerr = np.maximum(0.0, [y - ci[:, 0], ci[:, 1] - y])
        ax.errorbar(x, y, yerr=yerr, color=c, marker=marker, capsize=3, label=m)
    n = sorted({r["n"] for r in results})
    ax.set_xlabel("offset of the base frame along +y [mm]")
    ax.set_ylabel("success [%]")
    ax.set_ylim(-5, 105)
    ax.set_title(f"Adhesive strip: success against offset ({'/'.join(map(str, n))} trials per "
                 "point; 95 % intervals, across training seeds for SAC)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_sensitivity(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """One panel per knob: success rate (%) of every method at each of the knob's values, the
    chosen value shaded; ``rows`` are the sensitivity stage's (``knob``, ``value``, ``chosen``,
    ``label``, ``successes``, ``n``)."""
    knobs = list(dict.fromkeys(r["knob"] for r in rows))
    cols = min(3, len(knobs))
    nrows = math.ceil(len(knobs) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.2 * nrows), squeeze=False)
    labels = list(dict.fromkeys(r["label"] for r in rows))
    colors = dict(zip(labels, ("tab:blue", "tab:cyan", "tab:purple", "tab:gray", "tab:orange",
                               "tab:red", "tab:green"), strict=False))
    for ax, knob in zip(axes.flat, knobs, strict=False):
        mine = [r for r in rows if r["knob"] == knob]
        values = list(dict.fromkeys(knob_value(r["value"])
                                    for r in mine))
        for i, v in enumerate(values):
            if any(r["chosen"] and knob_value(r["value"]) == v
                   for r in mine):
                ax.axvspan(i - 0.4, i + 0.4, color="0.9", zorder=0)
        for j, label in enumerate(labels):
            pts = [(values.index(knob_value(r["value"])),
                    100 * r["successes"] / max(r["n"], 1)) for r in mine if r["label"] == label]
            if pts:
                x, y = zip(*pts, strict=True)
                # methods side by side around each value, so equal rates do not hide each other
                dx = 0.06 * (j - (len(labels) - 1) / 2)
                ax.plot(np.array(x) + dx, y, marker="osD^v<>"[j % 7], color=colors.get(label),
                        label=label, alpha=0.85)
        ax.set_xticks(range(len(values)), values, fontsize=8)
        ax.set_ylim(-5, 105)
        ax.set_title(knob, fontsize=10)
        ax.set_ylabel("success [%]")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(knobs):]:
        ax.axis("off")
    handles, names = axes.flat[0].get_legend_handles_labels()
    for ax in axes.flat:
        for h, name in zip(*ax.get_legend_handles_labels(), strict=True):
            if name not in names:
                handles.append(h)
                names.append(name)
    fig.legend(handles, names, loc="lower center", ncol=min(6, len(names)), fontsize=8)
    n = sorted({r["n"] for r in rows})
    fig.suptitle(f"Sensitivity: success per knob value ({'/'.join(map(str, n))} trials per "
                 "point; shaded: the chosen value)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    return _save(fig, path)


def plot_basis_choice(grid: Sequence[Mapping[str, Any]], picked: int, path: str | Path) -> Path:
    """Reproduction score and pre-flight verdict against the basis count (log axis)."""
    n = np.array([g["n_basis"] for g in grid], float)
    score = np.array([g["score"] for g in grid], float)
    ok = np.array([g["ok"] for g in grid], bool)
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    ax.plot(n, score, color="k", lw=0.8)
    ax.scatter(n[ok], score[ok], color="tab:green", zorder=3, label="check passed")
    ax.scatter(n[~ok], score[~ok], color="tab:red", marker="x", zorder=3,
               label="check predicts an FCI error")
    ax.axvline(picked, color="tab:blue", ls="--", label=f"picked: {picked:,}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("basis functions")
    ax.set_ylabel("reproduction error (sum of RMS / $e_{term}$)")
    ax.set_title("Automatic basis count (peg-in-hole)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def plot_check(result, path: str | Path) -> Path:
    """A pre-flight check (:class:`contact_skills.runtime.check.CheckResult`): each quantity as a
    fraction of its FCI limit over time, the check's margin, and the predicted violations."""
    u = result.utilisation()
    fig, axs = plt.subplots(3, 1, figsize=(9.0, 7.0), sharex=True)
    groups = (("Cartesian translation", ("v", "a", "j"), ("velocity", "acceleration", "jerk")),
              ("Cartesian rotation", ("omega", "alpha", "rot_jerk"),
               ("velocity", "acceleration", "jerk")),
              ("joints (worst joint)", ("dq", "ddq", "dddq"), ("velocity", "acceleration", "jerk")))
    for ax, (title, keys, names) in zip(axs, groups, strict=True):
        for k, name, c in zip(keys, names, ("tab:blue", "tab:orange", "tab:red"), strict=True):
            ax.plot(result.t, u[k], color=c, lw=0.8, label=name)
        ax.axhline(result.margin, color="k", ls="--", lw=0.8, label=f"{result.margin:.0%} margin")
        ax.axhline(1.0, color="k", lw=0.8, label="FCI limit")
        ax.set_ylabel("fraction of limit")
        ax.set_title(title, fontsize=9)
        ax.set_ylim(0, max(1.1, min(3.0, 1.05 * max(float(u[k].max()) for k in keys))))
        ax.grid(alpha=0.3)
    for t0, *_ in result.violations:
        for ax in axs:
            ax.axvline(t0, color="tab:red", alpha=0.3, lw=3)
    axs[0].legend(fontsize=7, ncol=5, loc="upper left")
    axs[-1].set_xlabel("time [s]")
    fig.suptitle(result.verdict if len(result.verdict) < 110 else result.verdict[:107] + "...",
                 fontsize=9)
    return _save(fig, path)
