"""Screenshots of the rerun view at postures C0, C2 and C4, to look at the layout.

    python scripts/screenshot_rerun.py SESSION.mcap --out-dir shots/
    python scripts/screenshot_rerun.py --plan demo --profiles-dir profiles --out-dir shots/

The scene (a recorded session, or a planned lift) is written to an .rrd, served by rerun's web
viewer on 127.0.0.1 (``rerun FILE.rrd --serve-web --bind 127.0.0.1``), and photographed with
headless Chromium (Debian's ``chromium``; software WebGL through SwiftShader) driven over the
DevTools protocol: the page is given time to load and draw, then for each posture a click on the
time slider puts the cursor at the posture's time, and the page is captured. Needs Pillow (to
find the slider on the page), rerun-sdk and tornado (a meshcat dependency) in this interpreter.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

POSTURES = (0, 2, 4)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_port(port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.2)
    raise SystemExit(f"nothing listens on 127.0.0.1:{port} after {timeout_s:g} s")


def scene_and_times(args: argparse.Namespace) -> tuple[object, dict[int, float]]:
    """The scene and the time of each posture on its timeline."""
    from liftcli.replay.scene import trajectory_scene

    if args.plan:
        from liftcli.pipeline import plan

        p = plan(args.plan, profiles_folder=args.profiles_dir)
        knots = p.trajectory.knot_times_s
        return trajectory_scene(p, p.rate_hz), {k: float(knots[k]) for k in POSTURES}
    from liftcli.replay.session import read_session, session_scene

    rec = read_session(args.session)
    scene = session_scene(rec)
    # the postures' times: the recorded keyframes (session time), else evenly over the lift
    frames = rec.meta_json("keyframes", None)
    if isinstance(frames, list) and len(frames) == 5:
        return scene, {k: float(frames[k]["t_s"]) for k in POSTURES}
    return scene, {k: scene.duration_s * k / 4 for k in POSTURES}


def time_bar(png: bytes) -> tuple[int, int, int]:
    """(y, x0, x1) of the collapsed time panel's slider: the longest dark run of pixels in a
    row of the bottom 80 rows."""
    import io

    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("L")
    w, h = img.size
    px = img.load()
    best = (0, 0, 0, 0)  # length, y, x0, x1
    for y in range(h - 80, h):
        run = 0
        for x in range(w):
            run = run + 1 if px[x, y] < 90 else 0
            if run > best[0]:
                best = (run, y, x - run + 1, x)
    if best[0] < w // 3:
        raise SystemExit("no time slider found at the bottom of the page")
    return best[1], best[2], best[3]


async def capture(
    ws_url: str, url: str, shots: list[tuple[float, Path]], span: tuple[float, float],
    settle_s: float,
) -> None:  # fmt: skip
    from tornado.websocket import websocket_connect

    ws = await websocket_connect(ws_url, max_message_size=1 << 28)
    counter = 0

    async def call(method: str, **params: object) -> dict:
        nonlocal counter
        counter += 1
        ws.write_message(json.dumps({"id": counter, "method": method, "params": params}))
        while True:
            raw = await ws.read_message()
            if raw is None:
                raise SystemExit("chromium closed the DevTools connection")
            msg = json.loads(raw)
            if msg.get("id") == counter:
                return msg

    async def screenshot() -> bytes:
        shot = await call("Page.captureScreenshot", format="png")
        return base64.b64decode(shot["result"]["data"])

    await call("Page.navigate", url=url)
    await asyncio.sleep(settle_s)
    y, x0, x1 = time_bar(await screenshot())
    t0, t1 = span
    for t_s, out in shots:
        if not t0 <= t_s <= t1:  # a session stopped before this posture
            print(f"skipped {out.name}: t = {t_s:g} s is past the recording's end ({t1:g} s)")
            continue
        # a click on the slider puts the time cursor there (and pauses)
        # the slider's dark bar spans the timeline; the cursor lands within about 0.4 s of
        # t_s on a 26 s lift (read in the time field at the bottom right of each picture)
        x = x0 + (x1 - x0) * (t_s - t0) / (t1 - t0)
        for kind in ("mousePressed", "mouseReleased"):
            await call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)
        await asyncio.sleep(max(5.0, settle_s / 5))
        out.write_bytes(await screenshot())
        print(f"wrote {out} (t = {t_s:g} s)")


def timeline_span(scene: object) -> tuple[float, float]:
    """The first and last time on the scene's timeline: the ends of rerun's slider."""
    ts = [scene.figure.t_s[0], scene.figure.t_s[-1]]  # type: ignore[attr-defined]
    for p in scene.plots:  # type: ignore[attr-defined]
        ts += [p.t_s[0], p.t_s[-1]]
    ts += [e.t_s for e in scene.events]  # type: ignore[attr-defined]
    return float(min(ts)), float(max(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("session", nargs="?", type=Path, help="a session recording (.mcap)")
    ap.add_argument("--plan", help="a profile id: screenshot its planned lift instead")
    ap.add_argument("--profiles-dir", type=Path, default=Path("profiles"))
    ap.add_argument("--out-dir", type=Path, default=Path("shots"))
    ap.add_argument("--prefix", default="rerun")
    ap.add_argument("--size", default="1600,1000", help="window size, W,H")
    ap.add_argument("--settle", type=float, default=45.0, help="seconds to load and draw")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    args = ap.parse_args()
    if not args.session and not args.plan:
        ap.error("give SESSION.mcap or --plan ID")

    from liftcli.replay.rerun_view import save_rrd, viewer_executable

    args.out_dir.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="liftcli-shots-"))
    scene, times = scene_and_times(args)
    rrd = save_rrd(scene, work / "view.rrd")  # type: ignore[arg-type]
    grpc, web = free_port(), free_port()
    env = {**os.environ, "RUST_LOG": "warn", "RERUN_APP_ONLY": "true"}
    viewer = subprocess.Popen(
        [str(viewer_executable()), str(rrd), "--serve-web", "--bind", "127.0.0.1",
         "--port", str(grpc), "--web-viewer-port", str(web)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    browser = None
    try:
        wait_port(web, 60)
        wait_port(grpc, 60)
        browser = subprocess.Popen(
            [args.chromium, "--headless", "--no-sandbox", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", f"--window-size={args.size}",
             "--hide-scrollbars", "--remote-debugging-address=127.0.0.1",
             "--remote-debugging-port=0", f"--user-data-dir={work / 'chromium'}",
             "about:blank"],
            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
            start_new_session=True,
        )  # fmt: skip
        assert browser.stderr is not None
        port = None
        for line in browser.stderr:
            if m := re.search(r"ws://127\.0\.0\.1:(\d+)/", line):
                port = int(m.group(1))
                break
        if port is None:
            raise SystemExit("chromium did not open its DevTools port")
        pages = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json").read())
        page = next(p for p in pages if p["type"] == "page")
        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        shots = [(times[k], args.out_dir / f"{args.prefix}-C{k}.png") for k in POSTURES]
        asyncio.run(
            capture(
                page["webSocketDebuggerUrl"],
                f"http://127.0.0.1:{web}/?url={source}",
                shots,
                timeline_span(scene),
                args.settle,
            )
        )
    finally:
        if browser is not None:
            os.killpg(browser.pid, signal.SIGTERM)
            browser.wait(10)
        viewer.terminate()
        viewer.wait(10)
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
