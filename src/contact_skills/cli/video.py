"""``video``: a stored simulated episode re-run and rendered to a video file (MuJoCo offscreen,
the force as an arrow, a timeline of F and K^p)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from contact_skills.cli.common import DEFAULT_DB, Db, Json, emit, open_store

__all__ = ["video"]


def _parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480)."""
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit()):
        raise typer.BadParameter(f"expected WIDTHxHEIGHT in pixels, e.g. 640x480, got {text!r}",
                                 param_hint="'--size'")
    return int(w), int(h)


def video(
    episode: Annotated[int, typer.Option(
        "--episode", metavar="ID", help="The stored simulated episode to render.")],
    out: Annotated[Path, typer.Option(
        "--out", metavar="FILE.mp4", dir_okay=False, help="The video file to write (H.264).")],
    fps: Annotated[float, typer.Option(
        "--fps", min=1.0, max=1000.0, help="Frames per second of episode time (the video "
        "plays in real time).")] = 30.0,
    size: Annotated[str, typer.Option(
        "--size", metavar="WxH", help="The frame's size in pixels, even, the timeline strip "
        "under the scene included.")] = "640x480",
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Re-run a stored simulated episode and render it to a video: a fixed camera on the
    contact (the TCP at first contact), the measured force as an arrow at the TCP, and under
    it a timeline of |F_ext| and K^p per axis with a cursor. The re-run must match the stored
    record's hash, else no file is written. Needs the video extra (pip install -e
    ".[video]") and a headless OpenGL library (Debian's libegl1 libegl-mesa0, or libosmesa6
    with MUJOCO_GL=osmesa). A real robot's episode cannot be re-run, so it has no video."""
    from contact_skills.experiments.video import import_imageio, render_episode

    width, height = _parse_size(size)
    import_imageio()  # the missing extra before opening anything
    with open_store(db) as store:
        result = render_episode(store, episode, out, fps=fps, size=(width, height))
    obj = result.as_dict()
    emit(as_json, obj, lambda c: typer.echo(
        f"{result.path}: {result.frames} frames, {result.seconds:.2f} s at {result.fps:g} fps, "
        f"{width}x{height}; re-run verified against {result.verified}"))
