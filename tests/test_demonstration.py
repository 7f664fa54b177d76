"""Demonstration validation and CSV import/export."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from contact_skills.core.demonstration import (
    COLUMNS,
    MIN_SAMPLES,
    Demonstration,
    DemonstrationError,
)
from contact_skills.core.spatial import quat_from_rotvec, quat_norm


def make_demo(n: int = 200, rate: float = 1000.0, seed: int = 0) -> Demonstration:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    positions = np.column_stack([0.4 + 0.1 * t, 0.01 * np.sin(5 * t), 0.3 - 0.05 * t])
    quaternions = quat_from_rotvec(np.column_stack([0.3 * t, 0.1 * np.ones(n), -0.2 * t]))
    wrenches = rng.normal(size=(n, 6))
    return Demonstration(t, positions, quaternions, wrenches, task="peg", sample_rate=rate)


def write(path: Path, rows: list[list[float]], header: str = ",".join(COLUMNS)) -> Path:
    path.write_text(header + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows))
    return path


def rows_of(demo: Demonstration) -> list[list[float]]:
    return np.hstack([demo.t[:, None], demo.positions, demo.quaternions, demo.wrenches]).tolist()


def assert_same(a: Demonstration, b: Demonstration) -> None:
    for name in ("t", "positions", "quaternions", "wrenches"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def expect_error(path: Path, *words: str, line: int | None = None, **kw) -> DemonstrationError:
    with pytest.raises(DemonstrationError) as info:
        Demonstration.from_csv(path, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    if line is not None:
        assert f"line {line}:" in msg
        assert info.value.line == line
    for w in words:
        assert w in msg, (w, msg)
    return info.value


# --- round trip ---------------------------------------------------------------------------------


def test_csv_round_trip_is_bit_exact(tmp_path):
    demo = make_demo()
    demo.to_csv(tmp_path / "d.csv")
    back = Demonstration.from_csv(tmp_path / "d.csv", task="peg")
    assert_same(demo, back)
    assert back.sample_rate == 1000.0
    assert back.task == "peg" and back.source == "csv"
    assert back.meta == {"file": "d.csv", "resampled": False, "raw_samples": 200}


def test_header_and_layout(tmp_path):
    make_demo().to_csv(tmp_path / "d.csv")
    lines = (tmp_path / "d.csv").read_text().splitlines()
    assert lines[0] == "t,x,y,z,qw,qx,qy,qz,fx,fy,fz,mx,my,mz"
    assert len(lines) == 201 and len(lines[1].split(",")) == 14


def test_columns_in_another_order_and_case_are_accepted(tmp_path):
    demo = make_demo()
    order = list(reversed(range(14)))
    rows = [[r[k] for k in order] for r in rows_of(demo)]
    write(tmp_path / "r.csv", rows, ",".join(COLUMNS[k].upper() for k in order))
    assert_same(demo, Demonstration.from_csv(tmp_path / "r.csv"))


def test_blank_lines_are_skipped_and_line_numbers_stay_true(tmp_path):
    rows = rows_of(make_demo(n=20))
    rows[15][9] = float("nan")
    text = ",".join(COLUMNS) + "\n\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows)
    (tmp_path / "b.csv").write_text(text)
    expect_error(tmp_path / "b.csv", "fy", "NaN", line=18)  # header 1, blank 2, row k at k + 3


# --- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize("value, word", [(float("nan"), "NaN"), (float("inf"), "infinite"),
                                         (float("-inf"), "infinite")])
def test_non_finite_values(tmp_path, value, word):
    rows = rows_of(make_demo())
    rows[41][10] = value  # fz of sample 41 -> line 43
    expect_error(write(tmp_path / "nan.csv", rows), "fz", word, "finite", line=43)


def test_nan_in_time(tmp_path):
    rows = rows_of(make_demo())
    rows[7][0] = float("nan")
    expect_error(write(tmp_path / "t.csv", rows), "t is NaN", line=9)


def test_duplicate_time_stamp(tmp_path):
    rows = rows_of(make_demo())
    rows[50][0] = rows[49][0]
    expect_error(write(tmp_path / "dup.csv", rows), "duplicate time stamp", line=52)


def test_time_going_backwards(tmp_path):
    rows = rows_of(make_demo())
    rows[60][0] = rows[58][0] - 1e-4
    expect_error(write(tmp_path / "back.csv", rows), "time goes backwards", "strictly increase",
                 line=62)


def test_quaternion_far_from_unit_is_rejected(tmp_path):
    rows = rows_of(make_demo())
    rows[30][4:8] = [0.9 * v for v in rows[30][4:8]]
    expect_error(write(tmp_path / "q.csv", rows), "quaternion norm 0.9", "far from 1", line=32)


def test_small_quaternion_drift_is_renormalised(tmp_path):
    demo = make_demo()
    rows = rows_of(demo)
    for r in rows[::3]:
        r[4:8] = [1.004 * v for v in r[4:8]]
    back = Demonstration.from_csv(write(tmp_path / "drift.csv", rows))
    np.testing.assert_allclose(quat_norm(back.quaternions), 1.0, atol=1e-15)
    np.testing.assert_allclose(back.quaternions, demo.quaternions, atol=1e-15)


def test_quaternion_sign_flips_are_repaired(tmp_path):
    demo = make_demo()
    rows = rows_of(demo)
    for r in rows[100:140]:
        r[4:8] = [-v for v in r[4:8]]
    back = Demonstration.from_csv(write(tmp_path / "flip.csv", rows))
    np.testing.assert_array_equal(back.quaternions, demo.quaternions)


@pytest.mark.parametrize("header, words", [
    ("t,x,y,z,qw,qx,qy,fx,fy,fz,mx,my,mz", ["missing column(s) qz"]),
    ("t,x,y,z,qw,qx,qy,qz,fx,fy,fz,mx,my,mz,extra", ["unexpected column(s) extra"]),
    ("t,x,y,z,qw,qx,qy,qz,fx,fy,fz,mx,my,my", ["duplicate column(s) my"]),
    ("time,x,y,z,qw,qx,qy,qz,fx,fy,fz,mx,my,mz",
     ["missing column(s) t", "unexpected column(s) time"]),
])
def test_wrong_header(tmp_path, header, words):
    n = len(header.split(","))
    rows = [[float(i)] + [1.0] * (n - 1) for i in range(20)]
    expect_error(write(tmp_path / "h.csv", rows, header), *words, "expected header", line=1)


def test_missing_header(tmp_path):
    p = tmp_path / "nohead.csv"
    p.write_text("".join(",".join(map(repr, r)) + "\n" for r in rows_of(make_demo())))
    expect_error(p, "no header", "expected header t,x,y,z", line=1)


def test_empty_file(tmp_path):
    p = tmp_path / "empty.csv"
    p.write_text("")
    expect_error(p, "empty file", line=1)


def test_header_only(tmp_path):
    expect_error(write(tmp_path / "h.csv", []), "no samples", line=1)


def test_missing_field_in_a_row(tmp_path):
    rows = rows_of(make_demo())
    del rows[12][5]
    expect_error(write(tmp_path / "short.csv", rows), "expected 14 fields, got 13", line=14)


def test_extra_field_in_a_row(tmp_path):
    rows = rows_of(make_demo())
    rows[3].append(1.0)
    expect_error(write(tmp_path / "long.csv", rows), "expected 14 fields, got 15", line=5)


def test_not_a_number(tmp_path):
    p = write(tmp_path / "txt.csv", rows_of(make_demo()))
    lines = p.read_text().splitlines()
    fields = lines[20].split(",")
    fields[9] = "abc"
    lines[20] = ",".join(fields)
    p.write_text("\n".join(lines) + "\n")
    expect_error(p, "column fy", "'abc' is not a number", line=21)


def test_too_few_samples(tmp_path):
    rows = rows_of(make_demo())[: MIN_SAMPLES - 1]
    expect_error(write(tmp_path / "few.csv", rows), f"only {MIN_SAMPLES - 1} samples",
                 f"at least {MIN_SAMPLES}", line=MIN_SAMPLES)


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nope.csv", "cannot read file")


# --- sampling -----------------------------------------------------------------------------------


def test_jitter_is_resampled_to_the_nominal_rate(tmp_path):
    demo = make_demo(n=500)
    rng = np.random.default_rng(1)
    rows = rows_of(demo)
    t = demo.t + rng.uniform(-2e-4, 2e-4, len(demo))
    t[0] = 0.0
    # the recorded samples are the true signal at the jittered times
    def truth(tt):
        return np.column_stack([0.4 + 0.1 * tt, 0.01 * np.sin(5 * tt), 0.3 - 0.05 * tt])

    for r, ti, pi, qi in zip(rows, t, truth(t), quat_from_rotvec(
            np.column_stack([0.3 * t, 0.1 * np.ones(len(t)), -0.2 * t])), strict=True):
        r[0], r[1:4], r[4:8] = float(ti), pi.tolist(), qi.tolist()
    back = Demonstration.from_csv(write(tmp_path / "jit.csv", rows))
    assert back.sample_rate == 1000.0 and back.meta["resampled"]
    steps = np.diff(back.t)
    np.testing.assert_allclose(steps, 1e-3, rtol=1e-9)
    np.testing.assert_allclose(back.positions, truth(back.t), atol=1e-7)  # linear interp.
    q_true = quat_from_rotvec(np.column_stack([0.3 * back.t, 0.1 * np.ones(len(back)),
                                               -0.2 * back.t]))
    np.testing.assert_allclose(back.quaternions, q_true, atol=1e-8)
    np.testing.assert_allclose(quat_norm(back.quaternions), 1.0, atol=1e-15)


def test_given_sample_rate_resamples(tmp_path):
    demo = make_demo(n=400, rate=1000.0)
    demo.to_csv(tmp_path / "d.csv")
    back = Demonstration.from_csv(tmp_path / "d.csv", sample_rate=800.0)
    assert back.sample_rate == 800.0 and back.meta["resampled"]
    np.testing.assert_allclose(np.diff(back.t), 1 / 800, rtol=1e-9)
    np.testing.assert_allclose(back.positions[:, 0], 0.4 + 0.1 * back.t, atol=1e-12)


def test_rate_estimated_from_regular_data(tmp_path):
    make_demo(rate=250.0).to_csv(tmp_path / "d.csv")
    back = Demonstration.from_csv(tmp_path / "d.csv")
    assert back.sample_rate == 250.0 and not back.meta["resampled"]


def test_gap_is_rejected_with_reason(tmp_path):
    rows = rows_of(make_demo())
    for r in rows[120:]:
        r[0] += 0.005
    expect_error(write(tmp_path / "gap.csv", rows), "irregular sampling", "gap of 0.006 s",
                 "nominal step is 0.001 s", "1000 Hz", "split the recording", line=122)


def test_short_step_is_rejected(tmp_path):
    demo = make_demo()
    demo.to_csv(tmp_path / "d.csv")
    expect_error(tmp_path / "d.csv", "short step", "nominal step is 0.005 s", line=3,
                 sample_rate=200.0)


def test_bad_sample_rate_argument(tmp_path):
    make_demo().to_csv(tmp_path / "d.csv")
    expect_error(tmp_path / "d.csv", "sample rate must be positive", sample_rate=-1.0)


# --- constructor --------------------------------------------------------------------------------


def test_constructor_validates():
    demo = make_demo(n=20)
    args = {"t": demo.t, "positions": demo.positions, "quaternions": demo.quaternions,
            "wrenches": demo.wrenches}
    with pytest.raises(DemonstrationError, match="wrenches must have shape"):
        Demonstration(**{**args, "wrenches": demo.wrenches[:, :5]})
    with pytest.raises(DemonstrationError, match="sample 3: duplicate time stamp"):
        Demonstration(**{**args, "t": np.r_[demo.t[:3], demo.t[2:19]]})
    with pytest.raises(DemonstrationError, match="sample_rate must be positive"):
        Demonstration(**args, sample_rate=0.0)
    with pytest.raises(DemonstrationError, match="only 5 samples"):
        Demonstration(*(a[:5] for a in args.values()))


def test_constructor_is_idempotent_and_clears_negative_zero():
    demo = make_demo()
    w = demo.wrenches.copy()
    w[0, 0] = -0.0
    d = Demonstration(demo.t, demo.positions, demo.quaternions, w)
    assert not np.signbit(d.wrenches[0, 0])
    again = Demonstration(d.t, d.positions, d.quaternions, d.wrenches)
    assert_same(d, again)
