"""Render what ``hybridopt view`` shows into a PNG with headless Chromium, for a person to look at.

    python benchmarks/screenshot_view.py [LIBRARY.h5] [--speed V] [--phase 0.3] [-o OUT.png]

It writes the meshcat page of one frame of the gait (the robot's visual geometry, contact-force arrows, the COM path
of two steps) and screenshots it. Needs Debian's ``chromium`` (``apt-get install -y chromium``); not part of CI.
WebGL runs on Chromium's software renderer here, so the first frame takes a few seconds.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def default_library() -> Path:
    g1 = ROOT / "library" / "g1_run.h5"
    return g1 if g1.exists() else ROOT / "library" / "rabbit_run.h5"


def still_page(library: Path, speed: float | None, phase: float) -> str:
    """The meshcat page of the frame at ``phase`` of the first step (a still: no animation to race against)."""
    from hybridopt.viz.context import open_context
    from hybridopt.viz.meshcat_view import GaitViewer
    from hybridopt.viz.playback import build_playback

    ctx = open_context(library)
    gait = ctx.select(speed)
    playback = build_playback(ctx.robot, gait, steps=2, fps=60)
    frame = min(len(playback.t) - 1, round(phase * gait.step_duration * playback.fps))
    print(f"{library.name}: {gait.name} ({gait.speed:.2f} m/s), frame {frame} (t = {playback.t[frame]:.3f} s)")
    with GaitViewer(ctx.robot) as viewer:
        viewer.load(playback)
        viewer.show_frame(playback, frame)
        return viewer.vis.static_html()


def screenshot(html: str, out: Path, size: tuple[int, int] = (1280, 800)) -> None:
    browser = next(
        (shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None
    )
    if browser is None:
        sys.exit("no chromium found: apt-get update && apt-get install -y chromium")
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "view.html"
        page.write_text(html, encoding="utf-8")
        profile = Path(tmp) / "profile"
        cmd = [
            browser,
            *FLAGS,
            f"--user-data-dir={profile}",
            f"--screenshot={out.resolve()}",
            f"--window-size={size[0]},{size[1]}",
            "--virtual-time-budget=5000",
            page.as_uri(),
        ]
        subprocess.run(cmd, check=True, timeout=120, capture_output=True)
    if not out.is_file() or out.stat().st_size == 0:
        sys.exit(f"chromium wrote no screenshot to {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("library", nargs="?", type=Path, default=default_library())
    parser.add_argument("--speed", type=float, help="gait nearest this speed (default: the middle gait)")
    parser.add_argument("--phase", type=float, default=0.3, help="step phase of the frame shown (default 0.3)")
    parser.add_argument("-o", "--output", type=Path, help="PNG (default: docs/figures/<library>_view.png)")
    args = parser.parse_args()
    out = args.output or ROOT / "docs" / "figures" / f"{args.library.stem}_view.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    screenshot(still_page(args.library, args.speed, args.phase), out)
    print(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
