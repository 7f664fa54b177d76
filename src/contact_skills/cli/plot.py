"""``plot``: the paper's force and stiffness figure (F_ext against F_d, K^p per axis) for any
stored episodes, overlaid and aligned at first contact."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from contact_skills.cli.common import DEFAULT_DB, Db, Json, emit, open_store, parse_seeds

if TYPE_CHECKING:
    from contact_skills.storage.store import Store

__all__ = ["plot"]


def plot(
    episode: Annotated[list[int] | None, typer.Option(
        "--episode", metavar="ID", help="Episode to draw; repeat it to overlay several "
        "(--episode 3 --episode 7).")] = None,
    episodes: Annotated[str | None, typer.Option(
        "--episodes", metavar="ID,ID,...", help="Several episodes to overlay, e.g. '3,7'.")
    ] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", metavar="FILE.png", dir_okay=False,
        help="The PNG to write (default: episode-ID.png, e.g. episode-3-7.png for two).")] = None,
    align: Annotated[bool | None, typer.Option(
        "--align/--no-align", help="Shift each episode's time so that its first contact is at "
        "0 (default: when there are several).")] = None,
    full: Annotated[bool, typer.Option(
        "--full", help="Re-run each compact simulated episode and draw its full, verified 1 kHz "
        "record (show --episode --full's re-run); default: the stored cycles (every 50th, "
        "and every one within 0.1 s of first contact and of the end).")] = False,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Draw F_ext against F_d and K^p per axis over time (TCP frame; the paper's Figs. 6-8)
    for one episode or several overlaid, and print the PNG's path. F_d is the wrench reference
    of the episode's DMP at each cycle. Several episodes are time-aligned at their first
    contact: the first cycle where the force (F_x, F_y, F_z) differs from its free-space level,
    its per-axis median over the episode's first 0.1 s, by more than 1 N (norm); an episode
    that never does stays unshifted."""
    from contact_skills.experiments.plots import first_contact, plot_episodes
    from contact_skills.storage.persistence import record_with_reference

    ids = list(episode or []) + (parse_seeds(episodes, "'--episodes'") if episodes else [])
    if not ids:
        raise typer.BadParameter("give --episode ID (repeatable) or --episodes ID,ID,...",
                                 param_hint="'--episode'")
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise typer.BadParameter(f"episode {', '.join(map(str, twice))} given twice",
                                 param_hint="'--episode'")
    path = out or Path(f"episode-{'-'.join(map(str, ids))}.png")
    with open_store(db) as store:
        references: dict[int, Any] = {}
        series = {_episode_label(store, i): record_with_reference(store, i, full, references)
                  for i in ids}
    path = plot_episodes(series, path, align=align)
    contacts = [first_contact(r.t, r.wrench) for r, _ in series.values()]
    result = {"path": str(path), "episodes": [
        {"id": i, "samples": len(r), "first_contact": None if k is None else float(r.t[k])}
        for i, (r, _), k in zip(ids, series.values(), contacts, strict=True)],
        "aligned": len(ids) > 1 if align is None else align}
    emit(as_json, result, lambda c: typer.echo(str(path)))


def _episode_label(store: Store, episode_id: int) -> str:
    """``episode 3: peg-in-hole trial 0, terminated (Fz), failed`` (an unknown id: one line)."""
    ep = store.get_episode(episode_id, with_arrays=False)
    why = f" ({ep.reason})" if ep.reason else ""
    return (f"episode {ep.id}: {ep.task} trial {ep.trial}, {ep.outcome}{why}, "
            f"{'success' if ep.success else 'failed'}")
