"""Videos of Table I's trials: per cell, its first success and its first failure, rendered.

:func:`render_trial_videos` is the last step of
:func:`~contact_skills.experiments.reproduction.reproduce` before the report: once the Table I
rows exist it picks, per cell (:func:`choose`, the rule :data:`RULE`), the first successful and
the first failed episode, and renders each with
:func:`~contact_skills.experiments.video.render_episode` (the stored trial re-run, its record
checked against the stored hash) into ``videos/<cell>-<outcome>-episode-<id>.mp4`` under the
run folder, at :data:`VIDEO_SIZE` and :data:`VIDEO_FPS`.

- **Resumable**: the episode's id is in the file's name, so a video already there is that
  episode's and is not rendered again; a video of the same cell and outcome for another episode
  (the store changed since) is removed, so the folder holds only what the report links.
- **Never fatal**: without OpenGL or the ``video`` extra nothing is rendered and the result
  says why in one line (the report prints it); an episode that cannot be re-run (its re-run
  differs from the stored one) is left out with its reason, and the other videos still render.

The result (``results["videos"]``) is JSON-ready; :mod:`.report` writes its section from it
alone, without importing this module.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from contact_skills.experiments.report import table_rows
from contact_skills.experiments.settings import Progress, quiet

if TYPE_CHECKING:
    from contact_skills.storage.store import Store

__all__ = ["OUTCOMES", "RULE", "VIDEO_FPS", "VIDEO_SIZE", "cell_name", "choose",
           "render_trial_videos", "unavailable", "video_path"]

VIDEO_SIZE = (320, 240)
"""(width, height) pixels, the timeline strip included. A quarter of the ``video`` command's
default 640x480: the tool in the fixture and the force's arrow stay visible, and a frame renders
(software OpenGL on CI) and encodes in about a quarter of the time, for up to 22 videos."""
VIDEO_FPS = 10.0
"""Frames per second of episode time. A third of the ``video`` command's default 30: the
approach, the first contact and the push each last longer than a second, so 10 frames a second
shows them, and the render is a third as long (the trial's re-run at 1 kHz is the rest)."""
OUTCOMES = ("success", "failure")
RULE = ("the first success and the first failure in the row's trial order (`episode_ids` in "
        "`results.json`, as `trial_successes` flags them: demonstration by demonstration, and "
        "training seed by seed for SAC, trials in order within each)")
"""Which episodes of a cell are rendered, as the report says it."""


def cell_name(cell: Mapping[str, Any]) -> str:
    """A Table I cell (:func:`~.report.table_rows`) as a file name: ``peg-100-basis``,
    ``strip-middle-original``, ``strip-sac-1mm``."""
    if cell["group"] == "peg":
        return f"peg-{cell['key']}-basis"
    where = "original" if cell["group"] == "original" else "1mm"
    return f"strip-{str(cell['key']).lower()}-{where}"


def _label(cell: Mapping[str, Any]) -> str:
    if cell["group"] == "peg":
        return f"peg-in-hole, {cell['key']:,} basis functions"
    where = "original" if cell["group"] == "original" else "1 mm shift"
    return f"strip, {cell['key']}, {where}"


def video_path(cell: str, outcome: str, episode_id: int) -> str:
    """The video's path relative to the run folder."""
    return f"videos/{cell}-{outcome}-episode-{episode_id}.mp4"


def choose(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per Table I cell that ran, the episodes to render by :data:`RULE`: ``cell``, ``label``,
    ``n`` (its trials) and per outcome of :data:`OUTCOMES` ``{"episode_id", "index"}`` (the
    index in the row's trial order) or ``None`` when the row has no such trial."""
    chosen = []
    for cell in table_rows(results):
        row = cell["ours"]
        if not row or not row.get("episode_ids"):
            continue
        ids, flags = list(row["episode_ids"]), list(row.get("trial_successes") or ())
        entry: dict[str, Any] = {"cell": cell_name(cell), "label": _label(cell), "n": len(ids)}
        for outcome, wanted in zip(OUTCOMES, (True, False), strict=True):
            i = next((i for i, f in enumerate(flags[:len(ids)]) if bool(f) is wanted), None)
            entry[outcome] = None if i is None else {"episode_id": int(ids[i]), "index": i}
        chosen.append(entry)
    return chosen


def unavailable() -> str | None:
    """Why no video can be rendered here (one line: the missing extra, or no headless OpenGL),
    or ``None``."""
    from contact_skills.core.extras import MissingExtra
    from contact_skills.experiments import video

    try:
        video.import_imageio()
        video.gl_context(64, 64).free()
    except (MissingExtra, video.NoOpenGL) as e:
        return _line(e)
    return None


def _line(e: BaseException) -> str:
    return (str(e).strip().splitlines() or [type(e).__name__])[0]


def _tidy(folder: Path, chosen: Sequence[Mapping[str, Any]]) -> None:
    """Remove each cell's videos of an outcome that are not of the episode chosen now."""
    for entry in chosen:
        for outcome in OUTCOMES:
            keep = entry[outcome] and video_path(entry["cell"], outcome,
                                                 entry[outcome]["episode_id"])
            for old in folder.glob(f"videos/{entry['cell']}-{outcome}-episode-*.mp4"):
                if old.relative_to(folder).as_posix() != keep:
                    old.unlink()


def render_trial_videos(store: Store, results: Mapping[str, Any], out_dir: str | Path, *,
                        fps: float = VIDEO_FPS, size: tuple[int, int] = VIDEO_SIZE,
                        progress: Progress = quiet) -> dict[str, Any]:
    """Render the episodes :func:`choose` picks into ``out_dir/videos`` (module docstring);
    what is missing only, and nothing when rendering is impossible here. One by one in this
    process: rendered in forked worker processes instead, after the parent had made an OpenGL
    context, the workers hung when tried.

    Returns
    -------
    dict
        ``rule``, ``fps``, ``size``, ``skipped`` (the one-line reason nothing could be rendered,
        or ``None``), ``rendered`` and ``reused`` (counts), ``seconds`` (wall time), and
        ``cells``: :func:`choose`'s entries, each chosen episode with ``path`` (relative to
        ``out_dir``; ``None`` if not rendered) and ``error`` (why not, or ``None``).
    """
    started, out = time.perf_counter(), Path(out_dir)
    chosen = choose(results)
    _tidy(out, chosen)
    picks = {video_path(e["cell"], o, e[o]["episode_id"]): e[o]
             for e in chosen for o in OUTCOMES if e[o]}
    for path, pick in picks.items():
        pick["path"], pick["error"] = path, None
    jobs = [_Job(pick["episode_id"], out / path, float(fps), (int(size[0]), int(size[1])), path)
            for path, pick in picks.items() if not (out / path).is_file()]
    skipped = unavailable() if jobs else None
    rendered = 0
    if skipped:
        for job in jobs:
            picks[job.key]["path"] = None
    else:
        label = "videos of Table I's trials"
        progress(label, 0, len(jobs))
        for done, (key, error) in enumerate((_render(store, j) for j in jobs), 1):
            if error:
                picks[key]["path"], picks[key]["error"] = None, error
            else:
                rendered += 1
            progress(label, done, len(jobs))
    return {"rule": RULE, "fps": fps, "size": list(size), "skipped": skipped,
            "rendered": rendered, "reused": len(picks) - len(jobs), "cells": chosen,
            "seconds": time.perf_counter() - started}


@dataclass(frozen=True)
class _Job:
    """One video to render: the episode, the file to write and its path as the report links it
    (``key``)."""

    episode_id: int
    out: Path
    fps: float
    size: tuple[int, int]
    key: str


def _render(store: Store, job: _Job) -> tuple[str, str | None]:
    """Render ``job``; ``(key, error)``, the error a line (the episode cannot be re-run as
    stored, say) or ``None``."""
    from contact_skills.experiments import video
    from contact_skills.storage.persistence import RegenerationError

    try:
        video.render_episode(store, job.episode_id, job.out, fps=job.fps, size=job.size)
    except (RegenerationError, ValueError, RuntimeError, OSError) as e:
        return job.key, _line(e)
    return job.key, None
