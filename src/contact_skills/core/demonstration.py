"""A recorded demonstration: time, TCP pose and flange wrench, validated; CSV import and export.

Shapes follow :mod:`contact_skills.core.spatial`: ``t`` (T,), ``positions`` (T, 3) in m,
``quaternions`` (T, 4) scalar first, ``wrenches`` (T, 6) as (Fx, Fy, Fz, Mx, My, Mz) in N and Nm,
in the TCP frame.

CSV layout
----------
One header line, then one sample per line, comma separated, the 14 columns ::

    t,x,y,z,qw,qx,qy,qz,fx,fy,fz,mx,my,mz

``t`` in s, ``x y z`` in m, ``qw qx qy qz`` a unit quaternion (scalar first), ``fx fy fz`` in N and
``mx my mz`` in Nm. The header is required; column names are case-insensitive and may come in any
order, but every column must be present exactly once and no other column is allowed.

On import, in this order: every value must be a finite number; time must strictly increase; each
quaternion's norm must be within :data:`QUAT_NORM_TOL` of 1 (smaller drift is renormalised); there
must be at least :data:`MIN_SAMPLES` samples. The nominal sample step is ``1 / sample_rate`` if
given, otherwise the median step. Steps within :data:`STEP_TOL` of nominal are accepted; if they are
not all on the nominal grid, the demonstration is resampled onto it (positions and wrenches
linearly, quaternions by slerp). A step outside that tolerance (a gap in the recording, or a burst)
is rejected. Sign flips in the quaternion sequence are repaired. Any problem raises
:class:`DemonstrationError` with one line ``FILE: line N: problem``, ``N`` counted as in an editor
(the header is line 1).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from contact_skills.core.spatial import quat_make_continuous

__all__ = [
    "COLUMNS",
    "MIN_SAMPLES",
    "QUAT_NORM_TOL",
    "STEP_TOL",
    "Demonstration",
    "DemonstrationError",
    "resample",
]

COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "fx", "fy", "fz", "mx", "my", "mz")
"""CSV columns, in the order :meth:`Demonstration.to_csv` writes them."""

MIN_SAMPLES = 10
"""Fewest samples a demonstration may have."""

QUAT_NORM_TOL = 1e-2
"""Quaternions with ``|norm - 1|`` below this are renormalised; larger deviations are rejected."""

STEP_TOL = 0.5
"""Each time step must lie within ``(1 +- STEP_TOL)`` times the nominal step."""

_GRID_TOL = 1e-6  # steps this close (relative) to nominal count as regular: left as recorded
_RENORM_TOL = 1e-12  # norms closer to 1 than this are left untouched (keeps round trips bit-exact)


class DemonstrationError(ValueError):
    """Invalid demonstration data; the message is one line that says where and what.

    ``path`` and ``line`` (1-based, the header being line 1) are set for CSV input, ``index`` (the
    0-based sample) for arrays; ``problem`` is the message without the location.
    """

    def __init__(
        self,
        problem: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        index: int | None = None,
    ) -> None:
        self.problem, self.path, self.line, self.index = problem, path, line, index
        where = []
        if path is not None:
            where.append(str(path))
        if line is not None:
            where.append(f"line {line}")
        elif index is not None:
            where.append(f"sample {index}")
        super().__init__(": ".join([*where, problem]).replace("\n", " "))


def _check(
    t: np.ndarray, positions: np.ndarray, quaternions: np.ndarray, wrenches: np.ndarray
) -> np.ndarray:
    """Validate arrays of matching length; return the quaternions with small drift renormalised.

    Raises :class:`DemonstrationError` with ``index`` set to the offending sample.
    """
    for name, arr in (("t", t[:, None]), ("positions", positions), ("quaternions", quaternions),
                      ("wrenches", wrenches)):
        bad = ~np.isfinite(arr)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            col = COLUMNS[{"t": 0, "positions": 1, "quaternions": 4, "wrenches": 8}[name] + j]
            what = "NaN" if math.isnan(arr[i, j]) else "infinite"
            raise DemonstrationError(f"{col} is {what} (every value must be a finite number)",
                                     index=int(i))
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0)) + 1
        kind = "duplicate time stamp" if steps[i - 1] == 0 else "time goes backwards"
        raise DemonstrationError(
            f"{kind}: t={t[i]!r} after t={t[i - 1]!r} (time must strictly increase)", index=i
        )
    norms = np.linalg.norm(quaternions, axis=1)
    drift = np.abs(norms - 1.0)
    if np.any(drift >= QUAT_NORM_TOL):
        i = int(np.argmax(drift >= QUAT_NORM_TOL))
        raise DemonstrationError(
            f"quaternion norm {norms[i]:.6g} is too far from 1 (tolerance {QUAT_NORM_TOL:g}; "
            "expected a unit quaternion qw,qx,qy,qz)",
            index=i,
        )
    if len(t) < MIN_SAMPLES:
        raise DemonstrationError(
            f"only {len(t)} samples, a demonstration needs at least {MIN_SAMPLES}",
            index=max(len(t) - 1, 0),
        )
    fix = (drift > _RENORM_TOL)[:, None]
    return np.where(fix, quaternions / norms[:, None], quaternions)


@dataclass
class Demonstration:
    """Validated arrays of one demonstration plus its metadata.

    Construction checks shapes, finiteness, strictly increasing time, quaternion norms and the
    sample count, renormalises small quaternion drift, repairs sign flips in the quaternion
    sequence (``q`` and ``-q`` are the same rotation) and turns ``-0.0`` into ``0.0`` (so that
    storage round trips are bit-exact). It does not resample: :meth:`from_csv` guarantees a uniform
    grid at ``sample_rate``, arrays passed here are trusted to be on one.
    """

    t: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    wrenches: np.ndarray
    task: str = "unknown"
    source: str = "unknown"
    sample_rate: float = 1000.0
    notes: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("t", "positions", "quaternions", "wrenches"):
            try:
                arr = np.array(getattr(self, name), dtype=float)
            except (TypeError, ValueError) as e:
                raise DemonstrationError(f"{name} is not a numeric array ({e})") from None
            arrays[name] = arr + 0.0  # -0.0 -> 0.0
        t = arrays["t"]
        if t.ndim != 1:
            raise DemonstrationError(f"t must have shape (T,), got {t.shape}")
        for name, width in (("positions", 3), ("quaternions", 4), ("wrenches", 6)):
            if arrays[name].shape != (len(t), width):
                raise DemonstrationError(
                    f"{name} must have shape ({len(t)}, {width}) to match t, "
                    f"got {arrays[name].shape}"
                )
        if not (isinstance(self.sample_rate, (int, float)) and math.isfinite(self.sample_rate)
                and self.sample_rate > 0):
            raise DemonstrationError(f"sample_rate must be positive, got {self.sample_rate!r}")
        self.sample_rate = float(self.sample_rate)
        q = _check(t, arrays["positions"], arrays["quaternions"], arrays["wrenches"])
        self.t, self.positions, self.wrenches = t, arrays["positions"], arrays["wrenches"]
        self.quaternions = quat_make_continuous(q)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, in s."""
        return float(self.t[-1] - self.t[0])

    def to_csv(self, path: str | Path) -> None:
        """Write the samples in the documented layout (:data:`COLUMNS`), losslessly.

        Values are written as the shortest decimal that reads back to the same float64.
        Metadata (task, source, notes) is not part of the CSV.
        """
        data = np.hstack([self.t[:, None], self.positions, self.quaternions, self.wrenches])
        with open(path, "w", newline="", encoding="utf-8") as f:
            f.write(",".join(COLUMNS) + "\n")
            f.writelines(",".join(map(repr, row)) + "\n" for row in data.tolist())

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        *,
        task: str = "unknown",
        sample_rate: float | None = None,
        source: str = "csv",
        notes: str = "",
    ) -> Demonstration:
        """Read and validate a CSV in the documented layout (see the module docstring).

        ``sample_rate`` (Hz) sets the nominal grid; by default it is estimated from the median
        time step. ``meta`` of the result records the file name and whether it was resampled.
        """
        path = Path(path)
        data, lines = _read_rows(path)
        t = data[:, 0]
        try:
            q = _check(t, data[:, 1:4], data[:, 4:8], data[:, 8:14])
        except DemonstrationError as e:
            raise DemonstrationError(e.problem, path=path, line=lines[e.index]) from None
        q = quat_make_continuous(q)

        steps = np.diff(t)
        if sample_rate is None:
            dt_med = float(np.median(steps))
            rel = np.abs(steps / dt_med - 1.0)
            if np.all(rel <= _GRID_TOL):  # regular: kept as recorded; 999.9999999999 -> 1000
                rate = float(f"{1.0 / dt_med:.9g}")
            elif np.all(rel <= STEP_TOL):  # jitter: a round rate from the mean step, more
                rate = float(f"{(len(t) - 1) / (t[-1] - t[0]):.3g}")  # accurate than the median
            else:  # a gap: reported below, against the median step
                rate = 1.0 / dt_med
        elif not (math.isfinite(sample_rate) and sample_rate > 0):
            raise DemonstrationError(f"sample rate must be positive, got {sample_rate!r}",
                                     path=path)
        else:
            rate = float(sample_rate)
        dt = 1.0 / rate
        off = np.abs(steps / dt - 1.0) > STEP_TOL
        if off.any():
            i = int(np.argmax(off)) + 1
            gap = steps[i - 1] > dt
            raise DemonstrationError(
                f"irregular sampling: {'gap' if gap else 'short step'} of {steps[i - 1]:.6g} s "
                f"before this sample, but the nominal step is {dt:.6g} s ({rate:g} Hz) and only "
                f"+-{STEP_TOL:.0%} jitter is resampled"
                + ("; data missing over a gap would be invented, split the recording here" if gap
                   else "; check the time column or the sample rate"),
                path=path, line=lines[i],
            )
        on_grid = bool(np.all(np.abs(steps / dt - 1.0) <= _GRID_TOL))
        p, w = data[:, 1:4], data[:, 8:14]
        if not on_grid:
            grid = t[0] + dt * np.arange(math.floor((t[-1] - t[0]) / dt + _GRID_TOL) + 1)
            p, q, w = resample(t, p, q, w, grid)
            t = grid
        meta = {"file": path.name, "resampled": not on_grid, "raw_samples": len(data)}
        try:
            return cls(t, p, q, w, task=task, source=source, sample_rate=rate, notes=notes,
                       meta=meta)
        except DemonstrationError as e:  # e.g. too few samples after resampling
            raise DemonstrationError(e.problem, path=path) from None


def _read_rows(path: Path) -> tuple[np.ndarray, list[int]]:
    """Parse the CSV into a (T, 14) array in :data:`COLUMNS` order and each row's line number."""
    try:
        f = open(path, newline="", encoding="utf-8-sig")  # noqa: SIM115 - `with f` below
    except OSError as e:
        raise DemonstrationError(f"cannot read file ({e.strerror or e})", path=path) from None
    with f:
        reader = csv.reader(f)
        try:
            header = next(reader, None)
            if header is None:
                raise DemonstrationError("empty file, expected a header " + ",".join(COLUMNS),
                                         path=path, line=1)
            order = _column_order(header, path)
            rows, lines = [], []
            for row in reader:
                if not row or all(not c.strip() for c in row):
                    continue  # blank line
                if len(row) != len(COLUMNS):
                    raise DemonstrationError(
                        f"expected {len(COLUMNS)} fields, got {len(row)}",
                        path=path, line=reader.line_num,
                    )
                values = []
                for k in order:
                    try:
                        values.append(float(row[k]))
                    except ValueError:
                        raise DemonstrationError(
                            f"column {header[k].strip()}: {row[k].strip()!r} is not a number",
                            path=path, line=reader.line_num,
                        ) from None
                rows.append(values)
                lines.append(reader.line_num)
        except (csv.Error, UnicodeDecodeError) as e:
            raise DemonstrationError(f"not a readable CSV file ({e})", path=path,
                                     line=reader.line_num or 1) from None
    if not rows:
        raise DemonstrationError(
            f"no samples after the header, a demonstration needs at least {MIN_SAMPLES}",
            path=path, line=1,
        )
    return np.array(rows, dtype=float), lines


def _column_order(header: list[str], path: Path) -> list[int]:
    """Index in ``header`` of each of :data:`COLUMNS`; raises on a wrong header."""
    names = [h.strip().lower() for h in header]
    expected = "expected header " + ",".join(COLUMNS)

    def bad(problem: str) -> DemonstrationError:
        return DemonstrationError(f"{problem}; {expected}", path=path, line=1)

    if all(_is_number(n) for n in names if n):
        raise bad("no header (the first line is data)")
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise bad("duplicate column(s) " + ",".join(dupes))
    missing = [c for c in COLUMNS if c not in names]
    extra = [h.strip() or "(empty)" for h, n in zip(header, names, strict=True) if n not in COLUMNS]
    if missing or extra:
        parts = (["missing column(s) " + ",".join(missing)] if missing else []) + (
            ["unexpected column(s) " + ",".join(extra)] if extra else [])
        raise bad(" and ".join(parts))
    return [names.index(c) for c in COLUMNS]


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def resample(t: np.ndarray, positions: np.ndarray, quaternions: np.ndarray,
             wrenches: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples at times ``t`` moved onto the times ``grid`` (within ``t``'s range): positions
    and wrenches linearly, the sign-continuous unit quaternions by slerp. Used to put jittered
    CSV rows, and a recording's lost cycles, on the uniform grid the DMP fit needs."""
    p = np.column_stack([np.interp(grid, t, c) for c in positions.T])
    w = np.column_stack([np.interp(grid, t, c) for c in wrenches.T])
    return p, _slerp(t, quaternions, grid), w


def _slerp(t: np.ndarray, q: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of a sign-continuous unit quaternion sequence at ``t_new``."""
    k = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, len(t) - 2)
    s = np.clip((t_new - t[k]) / (t[k + 1] - t[k]), 0.0, 1.0)[:, None]
    q0, q1 = q[k], q[k + 1]
    dot = np.clip(np.sum(q0 * q1, axis=1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-9  # nearly equal: linear interpolation is exact to rounding
    safe = np.where(small, 1.0, sin)
    a = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / safe)
    b = np.where(small, s, np.sin(s * theta) / safe)
    out = a * q0 + b * q1
    return out / np.linalg.norm(out, axis=1, keepdims=True)
