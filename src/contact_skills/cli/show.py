"""``show``: one stored demonstration, DMP or episode in full (an episode's re-run verified
against its stored hash with ``--full``)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any

import typer

from contact_skills.cli.common import DEFAULT_DB, Db, Json, emit, open_store, table
from contact_skills.cli.demonstrations import demo_summary

if TYPE_CHECKING:
    from contact_skills.storage.store import Store

__all__ = ["show"]


def show(
    demo_id: Annotated[int | None, typer.Argument(metavar="ID", help="Demonstration id.")] = None,
    dmp: Annotated[int | None, typer.Option("--dmp", help="Show this DMP instead.")] = None,
    episode: Annotated[int | None, typer.Option("--episode", help="Show this episode instead.")
                       ] = None,
    full: Annotated[bool, typer.Option(
        "--full", help="With --episode: re-run the simulated trial and verify its full 1 kHz "
        "record against the stored hash.")] = False,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Show a demonstration (show ID), a DMP (show --dmp ID) or an episode (show --episode ID
    [--full])."""
    if sum(x is not None for x in (demo_id, dmp, episode)) != 1:
        raise typer.BadParameter(
            "give a demonstration ID or --dmp ID or --episode ID, exactly one")
    if full and episode is None:
        raise typer.BadParameter("--full re-runs an episode; give --episode ID",
                                 param_hint="'--full'")
    with open_store(db) as store:
        if episode is not None:
            out = _episode_summary(store, episode, full)
            emit(as_json, out, lambda c: _render_episode(c, out))
            return
        if dmp is not None:
            info = store.dmp_info(dmp)
            _, arrays = store.get_dmp_arrays(dmp)
            info["arrays"] = {k: {"shape": list(v.shape), "dtype": str(v.dtype)}
                              for k, v in arrays.items()}
            emit(as_json, info, lambda c: _render_dmp(c, info))
            return
        demo = store.get_demonstration(demo_id)
        row = next(r for r in store.list_demonstrations() if r["id"] == demo_id)
    import numpy as np

    from contact_skills.core.demonstration import COLUMNS

    data = np.hstack([demo.t[:, None], demo.positions, demo.quaternions, demo.wrenches])
    channels = {c: {"min": float(data[:, i].min()), "max": float(data[:, i].max()),
                    "mean": float(data[:, i].mean())} for i, c in enumerate(COLUMNS)}
    out = {"id": demo_id, **demo_summary(demo), "created": row["created"],
           "n_dmps": row["n_dmps"], "channels": channels}

    def render(c) -> None:
        c.print(table(f"Demonstration {demo_id}", ["name", "value"],
                      [[k, v] for k, v in out.items() if k not in ("channels", "id")]))
        c.print(table("Channels", ["column", "min", "max", "mean"],
                      [[k, f"{v['min']:.6g}", f"{v['max']:.6g}", f"{v['mean']:.6g}"]
                       for k, v in channels.items()]))

    emit(as_json, out, render)


def _episode_summary(store: Store, episode_id: int, full: bool) -> dict[str, Any]:
    """An episode's columns and metadata, its stored form and size, and with ``full`` the
    verified re-run of its full record."""
    from contact_skills.storage.persistence import SIMULATED, load_record, regenerate_record

    ep = store.get_episode(episode_id, with_arrays=False)
    record = load_record(store, episode_id)
    out = {"id": ep.id, "task": ep.task, "dmp": ep.dmp_id, "policy": ep.policy_id,
           "trial": ep.trial, "seed": ep.seed, "stiffness": ep.stiffness,
           "offset": ep.metadata.get("offset"), "condition": ep.metadata.get("condition"),
           "source": ep.metadata.get("source", SIMULATED),
           "outcome": ep.outcome, "reason": ep.reason or None, "success": ep.success,
           "verdict": ep.metadata.get("verdict"), "info": ep.metadata.get("info"),
           "form": "full rate" if ep.full_rate else "compact", "cycles": record.meta["n_cycles"],
           "samples": len(record), "duration": float(record.t[-1] - record.t[0]),
           "bytes": store.episode_bytes(episode_id), "record_hash": ep.record_hash,
           "created": ep.created}
    if full:
        out["verified"] = regenerate_record(store, episode_id).meta["verified"]
    return out


def _render_episode(c, out: dict[str, Any]) -> None:
    c.print(table(f"Episode {out['id']}", ["name", "value"],
                  [[k, v] for k, v in out.items() if k not in ("id", "verified")]))
    if "verified" in out:
        c.print(f"full {out['cycles']}-cycle record regenerated and verified against "
                f"{out['verified']}", markup=False, highlight=False)


def _render_dmp(c, info: dict[str, Any]) -> None:
    c.print(table(f"DMP {info['id']}", ["name", "value"],
                  [["demonstration", info["demo_id"]], ["task", info["task"]],
                   ["basis functions", f"{info['n_basis']:,}"], ["created", info["created"]],
                   *[[f"params.{k}", v] for k, v in info["params"].items()]]))
    c.print(table("Arrays", ["name", "shape", "dtype"],
                  [[k, "x".join(map(str, v["shape"])) or "scalar", v["dtype"]]
                   for k, v in info["arrays"].items()]))
