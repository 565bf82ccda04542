#!/usr/bin/env python3
"""Screenshot liftcli's meshcat page with headless Chromium, at the lift's postures C0, C2, C4.

    python scripts/screenshot_meshcat.py [--session FILE.mcap | --plan PROFILE] [--out DIR]
                                         [--live]

Without ``--session`` or ``--plan`` it records a fresh session first (``liftcli session run demo
--robot mock --speed max`` in a temporary folder), so the pictures are of a real recording. It
writes the page (``meshcat.html``) and ``c0.png``, ``c2.png``, ``c4.png`` (the page opened at each
posture's lift time through its ``#t=SECONDS`` address), and ``no-webgl.png``, the same page in a
browser with WebGL turned off, which must show the page's message instead of an empty page.
``--live`` also screenshots the live server's page (``liftcli replay --viewer meshcat``) at C2,
``live-c2.png``. It prints each file written.

Chromium draws WebGL with SwiftShader, its software renderer (``--use-gl=swiftshader
--enable-unsafe-swiftshader``); ``--virtual-time-budget`` lets the page run its script and render
before the picture is taken. Debian's package is ``chromium`` (``/usr/bin/chromium``).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
WINDOW = (1280, 800)
BUDGET_MS = 5000  # virtual time for the page to build the scene and render
WEBGL_FLAGS = ("--use-gl=swiftshader", "--enable-unsafe-swiftshader")
NO_WEBGL_FLAGS = ("--disable-gpu", "--disable-webgl", "--disable-3d-apis")


def chromium() -> str | None:
    """The Chromium executable on PATH (Debian: chromium), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


def screenshot(url: str, out: Path, *, webgl: bool = True, budget_ms: int = BUDGET_MS) -> Path:
    """Open ``url`` in headless Chromium and save what it shows as ``out`` (PNG)."""
    exe = chromium()
    if exe is None:
        raise RuntimeError("no chromium on PATH (Debian: apt-get install chromium)")
    out.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="liftcli-chromium-") as profile:
        cmd = [
            exe,
            "--headless",
            "--no-sandbox",
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            f"--window-size={WINDOW[0]},{WINDOW[1]}",
            f"--virtual-time-budget={budget_ms}",
            *(WEBGL_FLAGS if webgl else NO_WEBGL_FLAGS),
            f"--screenshot={out}",
            url,
        ]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    if not out.is_file() or out.stat().st_size == 0:
        tail = (result.stderr or result.stdout).strip().splitlines()[-3:]
        raise RuntimeError(f"chromium wrote no {out.name} (exit {result.returncode}): {tail}")
    return out


def record_session(folder: Path) -> Path:
    """A demo session on the mock robot, recorded into ``folder``; its .mcap path."""
    cmd = [sys.executable, "-m", "liftcli", "session", "run", "demo", "--robot", "mock"]
    cmd += ["--speed", "max", "--profiles-dir", str(REPO / "profiles")]
    subprocess.run(cmd, cwd=folder, check=True, capture_output=True, text=True, timeout=300)
    (found,) = sorted(folder.glob("logs/**/*.mcap"))
    return found


def scene_and_postures(session: Path | None, plan_id: str | None) -> tuple[object, list[float]]:
    """The scene and the lift times of C0..C4: the plan's knots, or the session's (Table 2's
    times scaled to its duration, as the review's phases are)."""
    if plan_id is not None:
        from liftcli.pipeline import plan
        from liftcli.replay.scene import trajectory_scene

        p = plan(plan_id, profiles_folder=REPO / "profiles")
        return trajectory_scene(p, p.rate_hz), [float(t) for t in p.trajectory.knot_times_s]
    from liftcli.mechanics.compensation import PAPER_DURATION_S, TABLE2_TIMES_S
    from liftcli.replay.session import read_session, session_scene

    assert session is not None
    rec = read_session(session)
    scale = rec.duration_s / PAPER_DURATION_S
    knots = [t * scale for t in (*TABLE2_TIMES_S, PAPER_DURATION_S)]
    return session_scene(rec), knots


def take_all(
    out_dir: Path, session: Path | None = None, plan_id: str | None = None, live: bool = False
) -> list[Path]:
    """Write the page and its screenshots into ``out_dir``; the files written."""
    from liftcli.replay.meshcat_view import save_html, serve

    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="liftcli-shot-") as tmp:
        if session is None and plan_id is None:
            session = record_session(Path(tmp))
        scene, knots = scene_and_postures(session, plan_id)
        page = out_dir / "meshcat.html"
        save_html(scene, page, force=True)  # type: ignore[arg-type]
        url = page.resolve().as_uri()
        written = [page]
        for k in (0, 2, 4):
            written.append(screenshot(f"{url}#t={knots[k]:.3f}", out_dir / f"c{k}.png"))
        written.append(screenshot(url, out_dir / "no-webgl.png", webgl=False))
        if live:
            with serve(scene) as view:  # type: ignore[arg-type]
                written.append(screenshot(f"{view.url}#t={knots[2]:.3f}", out_dir / "live-c2.png"))
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--session", type=Path, help="a recorded session (.mcap)")
    group.add_argument("--plan", help="a profile id: its planned lift instead of a recording")
    parser.add_argument("--out", type=Path, default=Path("screenshots"), help="output folder")
    parser.add_argument("--live", action="store_true", help="also the live server's page")
    args = parser.parse_args(argv)
    for path in take_all(args.out, args.session, args.plan, args.live):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
