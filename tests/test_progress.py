"""The command line's progress bars: the ETA column and ``reproduce``'s stage bars, on a real
rich progress display with a controlled clock (no terminal needed)."""

from __future__ import annotations

import io

from rich.console import Console
from rich.progress import Progress

from contact_skills.cli.common import _eta
from contact_skills.cli.stage_bars import StageBars as _StageBars
from contact_skills.experiments import TRIALS


def _display(clock: list[float]) -> tuple[Progress, io.StringIO]:
    out = io.StringIO()
    return Progress(console=Console(file=out), get_time=lambda: clock[0]), out


def test_eta_is_the_mean_rate_since_the_start_over_the_work_done_now():
    clock = [0.0]
    progress, _ = _display(clock)
    task_id = progress.add_task("trials", total=10, completed=4, reused=4)
    task = progress.tasks[0]
    clock[0] = 30.0
    assert _eta(task) == "ETA -:--:--"  # nothing done yet this run: no rate
    progress.update(task_id, completed=6)  # 2 trials in 30 s, 4 left: 60 s
    assert _eta(task) == "ETA 0:01:00"
    clock[0] = 3 * 3600.0
    progress.update(task_id, completed=7)  # 3 in 3 h, 3 left
    assert _eta(task) == "ETA 3:00:00"
    progress.update(task_id, completed=10)
    assert _eta(task) == ""  # finished
    progress.add_task("no estimate", total=5, eta=False)
    assert _eta(progress.tasks[1]) == ""


def test_stage_bars_count_a_stage_s_trials_and_drop_finished_bars():
    clock = [0.0]
    progress, out = _display(clock)
    bars = _StageBars(progress, quiet=False)
    bars("stage: peg basis sweep", 0, 1)
    (stage,) = progress.tasks
    assert stage.description == "stage 1: peg basis sweep, trials so far"
    bars(f"{TRIALS}peg K600,13", 1, 4)  # one trial reused from the store
    bars(f"{TRIALS}peg K600,13", 2, 4)
    bars("fitting 100 basis functions", 0, 1)  # not trials: not counted
    assert (stage.completed, stage.total) == (2, 4)
    assert [t.description for t in progress.tasks[1:]] == ["  peg K600,13",
                                                           "  fitting 100 basis functions"]
    bars(f"{TRIALS}peg K600,13", 4, 4)
    bars(f"{TRIALS}peg K1000", 0, 2)
    assert (stage.completed, stage.total) == (4, 6)
    assert "  peg K600,13" not in [t.description for t in progress.tasks]  # done: gone
    clock[0] = 12.5
    bars("stage: peg basis sweep", 1, 1)
    assert progress.tasks == []
    assert "stage 1: peg basis sweep (12.5 s, 6 trials)" in out.getvalue()
    bars("stage: figures", 0, 1)
    bars("stage: figures", 1, 1)
    assert "stage 2: figures (0.0 s)" in out.getvalue()


def test_a_batch_s_stage_bar_has_an_eta_and_queued_conditions_no_bar_yet():
    """A batch announces its conditions at once: the stage's total is known and its ETA counts
    only trials run now; a condition's bar appears with its first trial of this run."""
    clock = [0.0]
    progress, _ = _display(clock)
    bars = _StageBars(progress, quiet=False)
    bars("stage: sensitivity", 0, 1)
    stage = progress.tasks[0]
    bars(f"{TRIALS}a", 2, 2)  # reused from the store
    for name in "bcd":
        bars(f"{TRIALS}{name}", 0, 2)
    assert (stage.completed, stage.total) == (2, 8) and len(progress.tasks) == 1
    clock[0] = 1.0
    assert _eta(stage) == "ETA -:--:--"  # the reused trials are no rate
    clock[0] = 10.0
    bars(f"{TRIALS}b", 1, 2)
    bars(f"{TRIALS}c", 1, 2)  # 2 trials in 10 s, 4 left
    assert _eta(stage) == "ETA 0:00:20"
    assert [t.description for t in progress.tasks[1:]] == ["  b", "  c"]
    bars(f"{TRIALS}b", 2, 2)
    assert [t.description for t in progress.tasks[1:]] == ["  c"]


def test_background_work_keeps_its_bar_across_stages_and_may_report_from_another_thread():
    import threading

    from contact_skills.experiments import BACKGROUND

    clock = [0.0]
    progress, _ = _display(clock)
    bars = _StageBars(progress, quiet=False)
    label = f"{BACKGROUND}SAC training on adhesive-strip, seed 1 (env steps)"
    bars("stage: peg basis sweep", 0, 1)
    thread = threading.Thread(target=lambda: [bars(label, k, 100) for k in range(0, 60, 10)])
    thread.start()
    for k in range(1, 5):  # the stage's own trials meanwhile, from this thread
        bars(f"{TRIALS}peg K600,13", k, 4)
    thread.join()
    bars("stage: peg basis sweep", 1, 1)
    (bar,) = progress.tasks  # the stage is over, the training is not
    assert (bar.description, bar.completed, bar.total) == (f"  {label}", 50, 100)
    bars("stage: baselines", 0, 1)
    bars(label, 100, 100)
    assert [t.description for t in progress.tasks] == ["stage 2: baselines, trials so far"]
