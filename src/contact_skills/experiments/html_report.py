"""``report.html``: a run folder's ``report.md`` as one page that opens from the file system.

:func:`write_html` turns the Markdown (with the ``markdown`` package and its ``tables``
extension) into HTML with its stylesheet inline, keeps every figure and video by its path
relative to the folder (any ``.mp4`` there is shown once in a ``<video controls>``: where the
Markdown shows or links it, else in a section of its own), and lists for
each condition of Table I the commands that look again at each of its episodes
(``contact-skills show --episode ID --full``, ``contact-skills video --episode ID --out ...``),
read from the folder's ``results.json``. The page names no network address: the folder is the
whole report, wherever it is copied.

A small script in the page marks every ``<img>`` and ``<video>`` with ``data-loaded`` (``yes``
once it has loaded, ``no`` on an error), so that a browser's dumped DOM tells whether every
file the page shows was found and decoded (``tests/test_html_report.py`` reads it from headless
Chromium).
"""

from __future__ import annotations

import html
import json
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from contact_skills.experiments.report import table_rows

__all__ = ["episode_commands", "write_html"]

_STYLE = """
body { font: 16px/1.5 system-ui, sans-serif; color: #1a1a1a; background: #fff;
       max-width: 60rem; margin: 2rem auto; padding: 0 1.5rem; }
h1, h2, h3 { line-height: 1.25; }
h1 { border-bottom: 2px solid #333; padding-bottom: .3rem; }
h2 { border-bottom: 1px solid #aaa; padding-bottom: .2rem; margin-top: 2.5rem; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 14px; }
th, td { border: 1px solid #888; padding: .25rem .5rem; vertical-align: top; }
th { background: #e8e8e8; }
tr:nth-child(even) td { background: #f6f6f6; }
img, video { max-width: 100%; height: auto; display: block; margin: 1rem 0; }
code, pre { font: 13px/1.4 ui-monospace, monospace; background: #f0f0f0; }
pre { padding: .5rem; overflow-x: auto; }
details { margin: .5rem 0; }
summary { cursor: pointer; font-weight: 600; }
td.ok { color: #176317; } td.fail { color: #a11; }
"""

# marks every image and video by whether it loaded; a browser's dumped DOM then tells
_SCRIPT = """
for (const el of document.querySelectorAll('img, video')) {
  const ok = el.tagName === 'IMG' ? () => el.naturalWidth > 0 : () => el.readyState >= 1;
  const mark = (v) => { el.dataset.loaded = v; };
  if (el.tagName === 'IMG' && el.complete) { mark(ok() ? 'yes' : 'no'); continue; }
  if (el.tagName === 'VIDEO' && el.readyState >= 1) { mark('yes'); continue; }
  el.addEventListener(el.tagName === 'IMG' ? 'load' : 'loadedmetadata',
                      () => mark(ok() ? 'yes' : 'no'));
  el.addEventListener('error', () => mark('no'), true);
}
"""

_URL = re.compile(r"\b(?:https?|ftp)://", re.IGNORECASE)
_MP4_IMG = re.compile(r'<img alt="([^"]*)" src="([^"]+\.mp4)"\s*/?>')
_MP4_LINK = re.compile(r'<a href="(?![a-z]+:)([^"]+\.mp4)">(.*?)</a>', re.IGNORECASE)


def write_html(out_dir: str | Path) -> Path:
    """Write ``out_dir/report.html`` from ``out_dir/report.md`` (and ``results.json``, if there,
    for the episodes' commands) and return its path.

    Raises
    ------
    FileNotFoundError
        If the folder has no ``report.md``.
    """
    import markdown

    out = Path(out_dir)
    source = out / "report.md"
    if not source.is_file():
        raise FileNotFoundError(f"no report.md in {out}: run `contact-skills reproduce` (or a "
                                f"study) with this folder as its output first")
    text = source.read_text()
    body = markdown.markdown(text, extensions=["tables"], output_format="html")
    # a video written into the Markdown as an image or as a link is a video here
    body = _MP4_IMG.sub(lambda m: _video(m.group(2), m.group(1)), body)
    body = _MP4_LINK.sub(lambda m: _video(html.unescape(m.group(1)),
                                          html.unescape(m.group(2))), body)
    body += _videos(out, text) + _commands(out)
    # no network address in the page: an external link keeps its text, not its target
    body = re.sub(r'<a href="[a-z]+://[^"]*">(.*?)</a>', r"\1", body, flags=re.IGNORECASE)
    body = _URL.sub(lambda m: m.group(0).split(":")[0] + ":&#8203;//", body)
    title = next((line.lstrip("# ").strip() for line in text.splitlines()
                  if line.startswith("# ")), "contact-skills report")
    page = (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n"
            f"<body>\n{body}\n<script>{_SCRIPT}</script>\n</body>\n</html>\n")
    path = out / "report.html"
    tmp = path.with_suffix(".html.tmp")
    tmp.write_text(page)
    tmp.replace(path)
    return path


def _video(src: str, caption: str = "") -> str:
    cap = f"<p><em>{html.escape(caption)}</em></p>\n" if caption else ""
    return (f'<video controls preload="metadata" src="{html.escape(src)}">'
            f"{html.escape(src)}</video>\n{cap}")


def _videos(out: Path, text: str) -> str:
    """A section with every ``.mp4`` of the folder that the Markdown does not show already."""
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.mp4"))
    files = [f for f in files if f not in text]
    if not files:
        return ""
    return "\n<h2>Videos</h2>\n" + "".join(
        f"<h3>{html.escape(f)}</h3>\n{_video(f)}" for f in files)


def episode_commands(episode_id: int) -> list[str]:
    """The commands that show episode ``episode_id`` again: its full-rate record (re-run and
    hash-checked), its video and its rerun recording."""
    return [f"contact-skills show --episode {episode_id} --full",
            f"contact-skills video --episode {episode_id} --out videos/episode-{episode_id}.mp4",
            f"contact-skills export --episode {episode_id} --rerun rerun/episode-{episode_id}.rrd"]


def _commands(out: Path) -> str:
    """Per condition of Table I (from ``results.json``), a folded table of its episodes with the
    commands of :func:`episode_commands`; a note where the results do not allow it."""
    path = out / "results.json"
    head = "\n<h2>Episodes per condition</h2>\n"
    if not path.is_file():
        return head + "<p>No results.json in this folder: no episodes to list.</p>\n"
    results = json.loads(path.read_text())
    rows = list(_conditions(results))
    if not rows:
        return head + "<p>The results list no condition with its episodes.</p>\n"
    intro = ("<p>Each condition's episodes in trial order, with the commands that show one "
             "again (run them where the store, <code>contact-skills.db</code> by default, is; "
             "<code>--db</code> names another).</p>\n")
    return head + intro + "".join(_condition(label, row) for label, row in rows)


def _conditions(results: Mapping[str, Any]) -> Iterator[tuple[str, Mapping[str, Any]]]:
    """``(label, summary)`` of each cell of Table I that ran, or, for results without Table I
    (a study's), of every condition summary at the results' top level."""
    try:
        cells = table_rows(results)
    except (KeyError, TypeError):
        cells = None
    if cells is not None:
        for c in cells:
            if c["ours"] and c["ours"].get("episode_ids"):
                what = f"{c['key']} basis functions" if c["group"] == "peg" else c["key"]
                yield f"{c['group']}: {what}", c["ours"]
        return
    for key, value in results.items():
        for r in value if isinstance(value, list) else ():
            if isinstance(r, Mapping) and r.get("episode_ids"):
                yield f"{key}: {r.get('condition', '?')}", r


def _blocks(row: Mapping[str, Any]) -> list[tuple[str, list[int]]]:
    """A row's episodes by where they come from: its ``per_demo`` blocks, in the order of its
    pooled ``episode_ids`` and ``trial_successes`` (a learned row's blocks run demonstration by
    demonstration within each training seed of ``per_train_seed``)."""
    blocks = row.get("per_demo") or [{"episode_ids": row["episode_ids"]}]
    seeds = row.get("per_train_seed") or []
    per_seed = max(1, len(blocks) // len(seeds)) if seeds else 0
    out = []
    for j, b in enumerate(blocks):
        where = f"demo {b['demo_seed']}, DMP {b['dmp_id']}" if "demo_seed" in b else ""
        if seeds and j // per_seed < len(seeds):
            where += f", training seed {seeds[j // per_seed]['train_seed']}"
        out.append((where, list(b["episode_ids"])))
    return out


def _condition(label: str, row: Mapping[str, Any]) -> str:
    ids = list(row["episode_ids"])
    ok = list(row.get("trial_successes") or [None] * len(ids))
    lines, i = [], 0
    for demo, block in _blocks(row):
        for trial, eid in enumerate(block):
            flag = ok[i] if i < len(ok) else None
            i += 1
            cls, word = {True: ("ok", "success"), False: ("fail", "failure")}.get(
                flag, ("", "?"))
            cmds = "<br>".join(f"<code>{html.escape(c)}</code>" for c in episode_commands(eid))
            lines.append(f'<tr><td>{html.escape(demo)}</td><td>{trial}</td><td>{eid}</td>'
                         f'<td class="{cls}">{word}</td><td>{cmds}</td></tr>\n')
    k = sum(1 for f in ok if f)
    return (f"<details><summary>{html.escape(label)}: {len(ids)} episodes, {k} successes"
            f"</summary>\n<table>\n<tr><th>demonstration</th><th>trial</th><th>episode</th>"
            f"<th>outcome</th><th>commands</th></tr>\n{''.join(lines)}</table>\n</details>\n")
