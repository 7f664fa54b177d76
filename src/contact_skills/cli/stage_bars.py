"""The progress of ``reproduce`` and of the studies as rich bars: the running stage with the
trials of its conditions done so far and an ETA, a bar per piece of work in flight under it, and
one line on stderr per finished stage (:class:`StageBars`). A module of its own because
``reproduce`` and the ``study`` commands share it."""

from __future__ import annotations

from typing import Any

__all__ = ["StageBars"]


class StageBars:
    """``reproduce``'s progress (:data:`contact_skills.runtime.background.Progress`) as rich bars:
    the running stage (``"stage: <name>"`` events) with the trials of its conditions met so far
    (done / total) and an ETA over them (a stage announces a batch's conditions when the batch
    starts, so that a stage run as one batch has its ETA from the first trial; trials reused from
    the store do not count as done this run), under it a bar per piece of work in flight (a
    condition's trials once its first trial of this run is in, SAC's steps, the
    demonstrations) with done / total and an ETA; a finished piece's bar goes, a finished stage
    leaves one line on stderr. Work in the background (labels prefixed with
    :data:`~contact_skills.experiments.BACKGROUND`, reported from another thread) keeps its bar
    across the stages until it is done."""

    def __init__(self, progress, quiet: bool) -> None:
        import threading

        self.progress, self.quiet = progress, quiet
        self.lock = threading.Lock()
        self.background: dict[str, Any] = {}
        self.stage: Any = None
        self.name = ""
        self.started = 0.0
        self.count = 0
        self.bars: dict[str, Any] = {}
        self.trials: dict[str, tuple[int, int]] = {}
        self.reused: dict[str, int] = {}  # a condition's trials done when it was announced

    def __call__(self, label: str, done: int, total: int) -> None:
        with self.lock:
            self._update(label, done, total)

    def _update(self, label: str, done: int, total: int) -> None:
        from contact_skills.experiments import BACKGROUND, TRIALS

        if label.startswith(BACKGROUND):
            bar = self.background.get(label)
            if bar is None:
                bar = self.background[label] = self.progress.add_task(
                    f"  {label}", total=total, completed=done, reused=done)
            self.progress.update(bar, completed=done, total=total)
            if done >= total:
                self.progress.remove_task(self.background.pop(label))
            return
        if label.startswith("stage: "):
            self._stage(label.removeprefix("stage: "), done >= total)
            return
        trials = label.startswith(TRIALS)
        first = self.reused.setdefault(label, done) if trials else done
        bar = self.bars.get(label)
        # a batch announces all its conditions at once: a condition's bar waits for its first
        # trial, not to fill the screen with bars of conditions still queued
        if bar is None and (not trials or first < done < total):
            bar = self.bars[label] = self.progress.add_task(
                f"  {label.removeprefix(TRIALS)}", total=total, completed=done, reused=done)
        elif bar is not None:
            self.progress.update(bar, completed=done, total=total)
        if bar is not None and done >= total:
            self.progress.remove_task(self.bars.pop(label))
        if trials and self.stage is not None:
            self.trials[label] = (done, total)
            self.progress.update(self.stage, completed=sum(d for d, _ in self.trials.values()),
                                 total=sum(t for _, t in self.trials.values()),
                                 reused=sum(self.reused[k] for k in self.trials))

    def _stage(self, name: str, finished: bool) -> None:
        if not finished:
            self.count += 1
            self.started = self.progress.get_time()
            self.trials.clear()
            self.reused.clear()
            self.stage = self.progress.add_task(f"stage {self.count}: {name}, trials so far",
                                                total=None, reused=0)
            return
        for bar in self.bars.values():
            self.progress.remove_task(bar)
        self.bars.clear()
        if self.stage is not None:
            self.progress.remove_task(self.stage)
            self.stage = None
        if not self.quiet:
            n = sum(t for _, t in self.trials.values())
            trials = f", {n} trials" if n else ""
            seconds = self.progress.get_time() - self.started
            self.progress.console.print(f"stage {self.count}: {name} ({seconds:.1f} s{trials})",
                                        markup=False, highlight=False)
