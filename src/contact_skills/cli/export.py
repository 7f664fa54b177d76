"""``export``: a stored episode's full-rate record, or a demonstration, as a rerun recording."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from contact_skills.cli.common import DEFAULT_DB, Db, Json, emit, open_store

__all__ = ["export"]


def export(
    rerun: Annotated[Path, typer.Option(
        "--rerun", metavar="FILE.rrd", dir_okay=False,
        help="The rerun recording to write (open it with `rerun FILE.rrd`).")],
    episode: Annotated[int | None, typer.Option(
        "--episode", metavar="ID", help="The stored episode to export.")] = None,
    demo: Annotated[int | None, typer.Option(
        "--demo", metavar="ID", help="Export this demonstration instead.")] = None,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Write a stored episode (--episode ID) or demonstration (--demo ID) to a rerun recording:
    the measured and commanded TCP pose per cycle with their paths, the wrench at the sensor
    against the DMP's reference F_d, K^p and K^o per axis, the stiffness at each of the
    source's requests (a policy's every 100 cycles) and the outcome at its time, on a `time`
    (s) and a `cycle` timeline. A compact simulated episode is re-run first and its full 1 kHz
    record verified against the stored hash (show --episode --full's re-run); a real robot's
    episode is stored at full rate. Needs the viz extra (pip install -e ".[viz]")."""
    from contact_skills.experiments.rerun_export import (
        import_rerun,
        request_cycles,
        write_demonstration,
        write_episode,
    )

    if (episode is None) == (demo is None):
        raise typer.BadParameter("give --episode ID or --demo ID, exactly one",
                                 param_hint="'--episode'")
    import_rerun()  # the missing extra before opening anything
    with open_store(db) as store:
        if demo is not None:
            result = write_demonstration(rerun, store.get_demonstration(demo),
                                         name=f"demonstration-{demo}")
        else:
            from contact_skills.storage.persistence import record_with_reference

            # the record at full rate (re-run if compact) and F_d at its cycles, as `plot` draws
            record, F_d = record_with_reference(store, episode, full=True)
            requests = request_cycles(store, episode, len(record))
            result = write_episode(rerun, record, F_d, requests, name=f"episode-{episode}")
            verified = record.meta.get("verified")
    obj = {**result.as_dict(), "verified": None if demo is not None else verified}
    emit(as_json, obj, lambda c: typer.echo(
        f"{result.path}: {result.what}, {result.rows} rows over {result.duration:.3f} s"
        + ("" if result.requests is None else f", {result.requests} stiffness requests")
        + ("" if obj["verified"] is None else f"; re-run verified against {obj['verified']}")
        + f", {result.bytes / 1e6:.1f} MB"))
