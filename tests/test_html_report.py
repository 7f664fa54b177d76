"""``report.html`` (issue 30, item 3) opened in a real browser: Debian's headless Chromium loads a
small report folder from the file system, every image and the video load (the page's own script
marks each by ``data-loaded``, read from the DOM Chromium dumps), the page names no network
address, and a screenshot of its first screen is not blank.

The browser test skips, saying why, only where no ``chromium`` is on PATH (``.ci/run`` installs
Debian's package when it is missing)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from contact_skills.experiments.html_report import write_html

REPORT = """# A small report

Two methods, one table.

| method | success |
| --- | ---: |
| low | 0 % |
| high | 96 % |

![A rising curve](figures/rising.png)

*A rising curve*

![A falling curve](figures/falling.png)

*A falling curve*
"""


def _folder(root: Path) -> tuple[Path, bool]:
    """A report folder: report.md with a table, two PNG figures, results.json with a condition's
    episodes and, if imageio can write one, a tiny mp4. Returns it and whether the mp4 is there.
    """
    out = root / "report"
    (out / "figures").mkdir(parents=True)
    for name, y in (("rising", np.arange(20.0) ** 2), ("falling", -np.arange(20.0))):
        fig, ax = plt.subplots(figsize=(5, 2.5))
        ax.plot(y)
        ax.set_title(name)
        fig.savefig(out / "figures" / f"{name}.png", dpi=80)
        plt.close(fig)
    (out / "report.md").write_text(REPORT)
    (out / "results.json").write_text(json.dumps(
        {"peg": [{"condition": "K600,13|off0mm", "episode_ids": [11, 12],
                  "trial_successes": [True, False]}]}))
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return out, False
    (out / "videos").mkdir()
    writer = imageio.get_writer(out / "videos" / "trial.mp4", format="FFMPEG", mode="I", fps=10,
                                codec="libx264", macro_block_size=2, ffmpeg_log_level="error")
    for i in range(10):
        frame = np.zeros((64, 96, 3), np.uint8)
        frame[:, : 9 * i + 6] = (40, 160, 220)
        writer.append_data(frame)
    writer.close()
    return out, True


def _chromium(exe: str, profile: Path, *args: str) -> str:
    """Run headless Chromium with a fresh profile and no network chatter; its stdout."""
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)
    assert done.returncode == 0, f"chromium failed ({done.returncode}): {done.stderr[-2000:]}"
    return done.stdout


def test_the_html_report_loads_in_headless_chromium(tmp_path):
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("no chromium on PATH: the browser test needs Debian's package "
                    "(apt-get install chromium; .ci/run installs it)")
    out, has_video = _folder(tmp_path)
    page = write_html(out)
    assert page == out / "report.html"
    text = page.read_text()
    assert not re.search(r"https?://", text), "the page names a network address"
    url = page.resolve().as_uri()

    # the DOM after load (virtual time lets the video's metadata arrive): the page's script has
    # marked every image and video by whether it loaded
    dom = _chromium(exe, tmp_path / "profile-dom", "--virtual-time-budget=10000", "--dump-dom",
                    url)
    images = re.findall(r"<img\b[^>]*>", dom)
    assert len(images) == 2, dom[:2000]
    for tag in images:
        assert 'data-loaded="yes"' in tag, f"an image did not load: {tag}"
    assert "<table>" in dom and "high" in dom  # the Markdown table rendered
    assert "contact-skills show --episode 12 --full" in dom  # a condition's episode commands
    assert "contact-skills video --episode 11 --out" in dom
    videos = re.findall(r"<video\b[^>]*>", dom)
    if has_video:
        assert len(videos) == 1, dom[:2000]
        src = re.search(r'src="([^"]+)"', videos[0]).group(1)
        assert (out / src).is_file(), src
        assert 'data-loaded="yes"' in videos[0], f"the video did not load: {videos[0]}"

    # the first screen, as a user opening the file sees it: not one colour
    shot = tmp_path / "first-screen.png"
    _chromium(exe, tmp_path / "profile-shot", f"--screenshot={shot}", "--window-size=1280,900",
              url)
    pixels = plt.imread(shot)
    assert pixels.shape[:2] == (900, 1280), pixels.shape
    rgb = (pixels[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    assert len(np.unique(rgb, axis=0)) > 50, "the screenshot has almost no distinct colours"
    assert rgb.std() > 10, f"the screenshot is nearly blank (sd {rgb.std():.1f})"


def test_a_folder_without_report_md_is_refused_in_one_line(tmp_path):
    with pytest.raises(FileNotFoundError) as e:
        write_html(tmp_path)
    message = str(e.value)
    assert "report.md" in message and "\n" not in message
    assert not (tmp_path / "report.html").exists()
