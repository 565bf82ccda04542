"""The meshcat adapter: one self-contained page holding the animation for every frame."""

from __future__ import annotations

import base64
import contextlib
import importlib
import json
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES

from liftcli.errors import InputError
from liftcli.pipeline import plan
from liftcli.replay.figure import SHIRT_RGB
from liftcli.replay.meshcat_view import (
    FLOAT32_EXT,
    _main_min_js,
    _meshcat,
    decode_html_commands,
    frame_indices,
    page_view,
    render_html,
    save_html,
    serve,
)
from liftcli.replay.scene import trajectory_scene

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))

# meshcat is a dev dependency: without it these tests fail (MissingDependencyError), not skip
meshcat = _meshcat()


@pytest.fixture(scope="module")
def scene() -> Any:
    p = plan("demo", profiles_folder=BUNDLED_PROFILES)
    return trajectory_scene(p)


@pytest.fixture(scope="module")
def page(scene: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_html(scene, tmp_path_factory.mktemp("html") / "demo.html")


def animations(commands: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"]: a["clip"] for a in anim["animations"]}


def track(clip: dict[str, Any], name: str, width: int) -> tuple[np.ndarray, np.ndarray]:
    (t,) = [t for t in clip["tracks"] if t["name"] == name]
    return np.asarray(t["times"]), np.asarray(t["values"]).reshape(-1, width)


def test_page_is_self_contained(page: Path) -> None:
    html = page.read_text(encoding="utf-8")
    assert "<script src" not in html and "<link" not in html
    assert _main_min_js() in html  # meshcat's viewer, inlined verbatim
    assert "</script>" not in _main_min_js()  # so inlining cannot end the script early
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", html))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls  # XML namespace names, never fetched
    assert "fetch(" not in html.split("var liftcliCommands")[1]


def test_every_frame_is_animated(page: Path, scene: Any) -> None:
    fig = scene.figure
    commands = decode_html_commands(page.read_text(encoding="utf-8"))
    clips = animations(commands)
    frames = np.arange(fig.n_frames)
    for part in fig.parts:
        if part.motion is None:
            continue
        clip = clips["/meshcat/liftcli/" + part.path]
        t, pos = track(clip, ".position", 3)
        np.testing.assert_array_equal(t, frames)
        np.testing.assert_allclose(pos[:, :2], part.motion.origin_m, atol=2e-6)
        _, q = track(clip, ".quaternion", 4)
        wrapped = np.angle(np.exp(1j * part.motion.angle_rad))
        np.testing.assert_allclose(2 * np.arctan2(q[:, 2], q[:, 3]), wrapped, atol=2e-6)
        assert (fig.n_frames - 1) / clip["fps"] == pytest.approx(scene.duration_s)
    arrow = clips["/meshcat/liftcli/chest_force"]
    _, scale = track(arrow, ".scale", 3)
    length = np.hypot(fig.chest_force.vector_m[:, 0], fig.chest_force.vector_m[:, 1])
    np.testing.assert_allclose(scale[:, 0], length, rtol=1e-6)
    # no limit in a plan: one arrow colour, always shown
    assert "/meshcat/liftcli/chest_force/unknown" in clips
    assert "/meshcat/liftcli/chest_force/over" not in clips
    # the out-of-reach marker is shown (scale 1) exactly where the legs cannot reach
    _, marker = track(clips["/meshcat/liftcli/person/out_of_reach"], ".scale", 3)
    np.testing.assert_array_equal(marker[:, 0] == 1.0, ~fig.legs.reachable)
    # the shapes are there too
    objects = [c["path"] for c in commands if c["type"] == "set_object"]
    assert any(p.startswith("/meshcat/liftcli/person/torso/") for p in objects)
    assert any(p.startswith("/meshcat/liftcli/robot/saddle/") for p in objects)


def test_long_recordings_are_decimated_evenly() -> None:
    idx = frame_indices(60001, 6000)
    assert len(idx) == 6000 and idx[0] == 0 and idx[-1] == 60000
    assert np.ptp(np.diff(idx)) <= 1
    np.testing.assert_array_equal(frame_indices(10, 6000), np.arange(10))


NODE_CHECK = r"""
// Decode the page's commands with meshcat's own bundle (its msgpack) and play the animation
// with its three.js, in node, behind a stub DOM: what a browser would do, minus the drawing.
const fs = require('fs');
const [page, bundle, t] = process.argv.slice(2);
const el = () => ({ appendChild() {}, style: {}, sheet: { insertRule() {} },
                    addEventListener() {}, setAttribute() {} });
global.window = global; global.self = global;
global.document = { createElement: el, createTextNode: () => ({}), head: el(), body: el(),
                    addEventListener() {}, getElementsByTagName: () => [el()] };
Object.defineProperty(global, 'navigator', { value: { userAgent: 'node', platform: 'linux',
                      appVersion: '5.0', vendor: '', language: 'en' }, configurable: true });
global.HTMLCanvasElement = function () {}; global.HTMLCanvasElement.prototype = { toBlob() {} };
global.Worker = function () {}; global.Blob = function () {};
global.URL = { createObjectURL() { return ''; } };
const mod = { exports: {} };
new Function('module', 'exports', fs.readFileSync(bundle, 'utf8'))(mod, mod.exports);
const MeshCat = mod.exports;
const html = fs.readFileSync(page, 'utf8');
const key = 'var liftcliCommands = [';
const start = html.indexOf(key) + key.length;
const list = JSON.parse('[' + html.slice(start, html.indexOf('];', start)) + ']');
const seen = {}; let anim = null;
const sink = { handle_command(cmd) { seen[cmd.type] = (seen[cmd.type] || 0) + 1;
                                     if (cmd.type === 'set_animation') anim = cmd; } };
for (const text of list) {
  const bytes = Uint8Array.from(Buffer.from(text, 'base64'));
  MeshCat.Viewer.prototype.handle_command_bytearray.call(sink, bytes);
}
const loader = new MeshCat.THREE.ObjectLoader();
const out = {};
for (const a of anim.animations) {
  const clip = Object.values(loader.parseAnimations([a.clip]))[0];
  const g = new MeshCat.THREE.Group();
  const mixer = new MeshCat.THREE.AnimationMixer();
  mixer.clipAction(clip, g).play();
  mixer.update(Number(t));
  out[a.path] = { duration: clip.duration, position: g.position.toArray(),
                  scale: g.scale.toArray() };
}
console.log(JSON.stringify({ seen, out }));
"""


@pytest.mark.subprocess
@pytest.mark.skipif(
    shutil.which("node") is None,
    reason="node is not on PATH (Node.js is not a Python dependency; install it to play the page)",
)
def test_meshcats_own_bundle_plays_the_page(page: Path, scene: Any, tmp_path: Path) -> None:
    script = tmp_path / "check.js"
    script.write_text(NODE_CHECK)
    bundle = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    result = subprocess.run(
        ["node", str(script), str(page), str(bundle), "12.5"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    got = json.loads(result.stdout.strip().splitlines()[-1])
    assert got["seen"]["set_animation"] == 1 and got["seen"]["set_object"] > 10
    fig = scene.figure
    i = int(np.argmin(np.abs(fig.t_s - 12.5)))
    torso = got["out"]["/meshcat/liftcli/person/torso"]
    assert torso["duration"] == pytest.approx(scene.duration_s, rel=1e-6)
    np.testing.assert_allclose(torso["position"][:2], fig.legs.hip_m[i], atol=1e-5)


@pytest.mark.subprocess
@pytest.mark.xdist_group("live-viewer-ports")  # see tests/test_replay_live.py
def test_live_server_holds_the_same_animation(scene: Any) -> None:
    """The live viewer: meshcat's own server, and its own static export of what it holds."""
    live = serve(scene)
    try:
        assert live.url.startswith("http://127.0.0.1:")
        html = live.static_html()
    finally:
        live.close()
    import umsgpack

    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    commands = [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]
    clips = animations(commands)
    times = [t for t in clips["/meshcat/liftcli/person/calf"]["tracks"] if t["name"] == ".position"]
    ext = times[0]["times"]
    assert ext.type == FLOAT32_EXT
    np.testing.assert_array_equal(np.frombuffer(ext.data, "<f4"), np.arange(scene.figure.n_frames))


def test_save_refuses_bad_names(scene: Any, tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"\.html"):
        save_html(scene, tmp_path / "out.rrd")
    with pytest.raises(InputError, match="does not exist"):
        save_html(scene, tmp_path / "nope" / "out.html")
    assert list(tmp_path.iterdir()) == []
    assert render_html(scene).startswith("<!DOCTYPE html>")


# ---------------------------------------------------------------------------------------------
# The page: side view, controls on the page, a message without WebGL.

PAGE_SCRIPT_CHECK = r"""
// Run the page's own script in node against a stand-in viewer and DOM: where it puts the
// camera, what the time bar does, what it shows without WebGL, and what its phase line says.
const fs = require('fs');
const [scriptPath, hash, webgl, duration] = process.argv.slice(2);
const els = {};
const el = (id) => (els[id] = els[id] || { id, style: {}, textContent: '', value: '0' });
global.window = { location: { hash }, WebGLRenderingContext: webgl === '1' ? {} : undefined };
global.document = { getElementById: el, activeElement: null,
  createElement: () => ({ getContext: () => (webgl === '1' ? {} : null) }) };
global.requestAnimationFrame = () => 0;
const v3 = () => ({ x: 0, y: 0, z: 0, set(x, y, z) { this.x = x; this.y = y; this.z = z; } });
const calls = [];
let built = 0;
global.MeshCat = { Viewer: function (pane) {
  built += 1;
  this.camera = { position: v3(), fov: 75 };
  this.controls = { target: v3(), update() { calls.push('controls.update'); } };
  this.set_3d_pane_size = () => calls.push('resize');
  this.set_property = (path, k, v) => calls.push(['set_property', path, k, v]);
  this.animator = { time: 0, duration: Number(duration), playing: true, seeks: [],
    pause() { this.playing = false; }, play() { this.playing = true; },
    reset() { this.time = 0; }, seek(t) { this.seeks.push(t); },
    display_progress(t) { this.time = t; } };
} };
el('meshcat-pane').clientWidth = 1280; el('meshcat-pane').clientHeight = 800;
eval(fs.readFileSync(scriptPath, 'utf8'));
let fed = 0;
const viewer = liftcliStart(() => { fed += 1; });
const styles = {};
for (const [k, e] of Object.entries(els)) styles[k] = e.style.display || '';
const out = { built, fed, styles };
if (viewer) {
  const cam = viewer.camera;
  out.camera = { position: cam.position, target: viewer.controls.target, fov: cam.fov };
  out.seeks = viewer.animator.seeks.slice();
  out.playing = viewer.animator.playing;
  out.clock = els['liftcli-clock'].textContent;
  out.span = el('liftcli-span').textContent; out.caption = el('liftcli-caption').textContent;
  out.strip = el('liftcli-spans').innerHTML;
  el('liftcli-time').value = '7.5'; els['liftcli-time'].oninput();
  out.slider_seek = viewer.animator.seeks[viewer.animator.seeks.length - 1];
  els['liftcli-play'].onclick();
  out.played = viewer.animator.playing;
  out.calls = calls.filter((c) => Array.isArray(c));
}
console.log(JSON.stringify(out));
"""

needs_node = pytest.mark.skipif(shutil.which("node") is None, reason="node is not on PATH")


def run_page_script(
    scene: Any, tmp_path: Path, hash_: str, webgl: bool, duration_s: float = 26.0
) -> dict[str, Any]:
    """The page's own script run in node (``PAGE_SCRIPT_CHECK``) opened at ``hash_``, with or
    without WebGL, against a viewer whose animation lasts ``duration_s``: what it did."""
    html = render_html(scene)
    view = json.loads(re.search(r"var LIFTCLI_VIEW = (\{.*?\});", html).group(1))  # type: ignore[union-attr]
    assert view == page_view(scene)
    script = html.split("<script>")[-1].split("var liftcliCommands")[0]
    (tmp_path / "page.js").write_text(script)
    (tmp_path / "check.js").write_text(PAGE_SCRIPT_CHECK)
    result = subprocess.run(
        ["node", str(tmp_path / "check.js"), str(tmp_path / "page.js"), hash_,
         "1" if webgl else "0", f"{duration_s!r}"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    return dict(json.loads(result.stdout.strip().splitlines()[-1]))


def test_page_view_is_the_figures_extent(scene: Any) -> None:
    view = page_view(scene)
    x0, x1, y0, y1 = scene.figure.bounds_m()
    assert (view["x0"], view["x1"], view["y0"], view["y1"]) == pytest.approx(
        (x0, x1, y0, y1), abs=1e-4
    )
    assert view["t0_s"] == scene.figure.t_s[0] and view["duration_s"] == scene.duration_s


@pytest.mark.subprocess
@needs_node
def test_page_opens_on_a_side_view_with_the_time_bar(scene: Any, tmp_path: Path) -> None:
    """The camera looks along the robot's lateral z (in the camera's frame the robot frame is
    three.js's own: meshcat's z-up turn and its camera's turn back cancel), at the middle of
    the figure, from far enough to hold all of it; ``#t=`` opens the page paused there."""
    got = run_page_script(scene, tmp_path, "#t=12.5", webgl=True)
    assert got["built"] == 1 and got["fed"] == 1
    pos, target = got["camera"]["position"], got["camera"]["target"]
    view = page_view(scene)
    cx, cy = 0.5 * (view["x0"] + view["x1"]), 0.5 * (view["y0"] + view["y1"])
    assert (pos["x"], target["x"]) == pytest.approx((cx, cx))
    assert pos["y"] == pytest.approx(target["y"]) and abs(pos["y"] - cy) < 0.2
    assert target["z"] == 0 and pos["z"] > 0  # looking straight along -z: the sagittal plane
    half_h = pos["z"] * math.tan(math.radians(got["camera"]["fov"]) / 2)
    assert (
        half_h * 2 > view["y1"] - view["y0"] and half_h * 2 * 1280 / 800 > view["x1"] - view["x0"]
    )
    # the time bar: visible, opened at 12.5 s and paused, the slider seeks, play plays
    assert got["styles"].get("liftcli-bar", "") != "none"
    assert got["styles"].get("liftcli-nowebgl", "") != "block"
    assert got["seeks"] == [pytest.approx(12.5 - view["t0_s"])] and not got["playing"]
    assert got["clock"] == "t = 12.50 s"
    assert got["slider_seek"] == 7.5 and got["played"]
    assert ["set_property", ["Axes"], "visible", False] in got["calls"]


@pytest.mark.subprocess
@needs_node
def test_page_says_so_without_webgl(scene: Any, tmp_path: Path) -> None:
    got = run_page_script(scene, tmp_path, "", webgl=False)
    assert got["built"] == 0 and got["fed"] == 0 and "camera" not in got
    assert got["styles"]["liftcli-nowebgl"] == "block"
    assert got["styles"]["meshcat-pane"] == "none" and got["styles"]["liftcli-bar"] == "none"


def test_page_holds_the_message_and_the_controls(page: Path) -> None:
    html = page.read_text(encoding="utf-8")
    body = html.split("<body>")[1]
    assert '<div id="liftcli-nowebgl">' in body and "This page needs WebGL" in body
    # the other way, in words: the page is the core's and names no flag (cli/flags.py does)
    assert "open the recording in rerun" in body and "--" not in body.split("<script")[0]
    assert '<button id="liftcli-play"' in body and '<input id="liftcli-time" type="range"' in body
    assert "<noscript>" in body
    # what the marks mean, in the corner, from the figure's own figures (it had no legend)
    legend = body.split('<div id="liftcli-legend">')[1].split("</div>")[0]
    assert "chest force: the arrow, 1.5 mm per N; green under 80% of the limit" in legend
    assert (
        "a tick every 100 N" in legend and "Faint outline: where the holder is commanded" in legend
    )
    # the bar is shown by default, the message hidden until the script finds no WebGL
    style = html.split("<style>")[1].split("</style>")[0]
    bar = style.split("#liftcli-bar {")[1].split("}")[0]
    assert "display: flex" in bar
    assert "display: none" in style.split("#liftcli-nowebgl {")[1].split("}")[0]


# ---------------------------------------------------------------------------------------------
# Screenshots with headless Chromium (skipped without it).

screenshot_script = importlib.import_module("screenshot_meshcat")
needs_chromium = pytest.mark.skipif(
    screenshot_script.chromium() is None, reason="no chromium on PATH (Debian: chromium)"
)


def shirt_centroid(png: Path) -> tuple[float, float, int]:
    """Pixel centroid (x, y) and count of the shirt's colour, shaded or lit."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    target = np.array(SHIRT_RGB, dtype=float)
    # Lambert shading scales the colour: compare chromaticity, and ask for some brightness
    norm = img / np.maximum(img.sum(axis=2, keepdims=True), 1.0)
    chroma = target / target.sum()
    mask = (np.abs(norm - chroma).sum(axis=2) < 0.03) & (img.sum(axis=2) > 200)
    ys, xs = np.nonzero(mask)
    return (
        float(xs.mean()) if len(xs) else math.nan,
        float(ys.mean()) if len(ys) else math.nan,
        int(mask.sum()),
    )


@pytest.mark.subprocess
@needs_chromium
def test_screenshots_show_the_person_lifted_in_a_side_view(scene: Any, tmp_path: Path) -> None:
    """The page in Chromium (SwiftShader's WebGL) at C0 and C4: the torso is on the screen,
    and from C0 to C4 it rises (up the screen) and moves toward the robot (left), as the
    side view shows it; without WebGL the page shows its message (dark text on white)."""
    from PIL import Image

    page = save_html(scene, tmp_path / "demo.html")
    url = page.resolve().as_uri()
    knots = [float(t) for t in (0.0, scene.duration_s)]
    c0 = screenshot_script.screenshot(f"{url}#t={knots[0]}", tmp_path / "c0.png")
    c4 = screenshot_script.screenshot(f"{url}#t={knots[1]}", tmp_path / "c4.png")
    x0, y0, n0 = shirt_centroid(c0)
    x4, y4, n4 = shirt_centroid(c4)
    assert n0 > 5000 and n4 > 5000, (n0, n4)
    assert y4 < y0 - 40  # lifted: at least 40 px higher on an 800 px screen
    assert x4 < x0 - 40  # toward the robot, which is on the left
    bar = np.asarray(Image.open(c0).convert("RGB"))[-20:, 300:900].mean(axis=(0, 1))
    assert bar.max() < 80  # the time bar's dark strip along the bottom
    bare = screenshot_script.screenshot(url, tmp_path / "no-webgl.png", webgl=False)
    img = np.asarray(Image.open(bare).convert("L"), dtype=float)
    assert (img > 240).mean() > 0.9 and (img < 80).sum() > 500  # a page of text, not a scene
    _, _, n_bare = shirt_centroid(bare)
    assert n_bare == 0


# ---------------------------------------------------------------------------------------------
# The live server: loopback only, and nothing left after close().


def listening_sockets(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket ``pid`` listens on, from /proc (Linux)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            link = os.readlink(fd)
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
    out = []
    for table, width in (("tcp", 8), ("tcp6", 32)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # LISTEN
                addr, port = cols[1].split(":")
                if width == 8:
                    ip = socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr)[::-1])
                else:
                    ip = socket.inet_ntop(
                        socket.AF_INET6,
                        b"".join(bytes.fromhex(addr[i : i + 8])[::-1] for i in range(0, 32, 8)),
                    )
                out.append((ip, int(port, 16)))
    return out


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


needs_proc = pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc")


@pytest.mark.subprocess
@pytest.mark.xdist_group("live-viewer-ports")  # see tests/test_replay_live.py
@needs_proc
def test_live_server_listens_on_loopback_only_and_close_leaves_nothing(scene: Any) -> None:
    live = serve(scene)
    try:
        web_port = int(live.url.split(":")[2].split("/")[0])
        zmq_port = int(live.zmq_url.rsplit(":", 1)[1])
        listening = listening_sockets(live.pid)
        assert sorted(listening) == sorted([("127.0.0.1", web_port), ("127.0.0.1", zmq_port)])
        assert live.url.startswith("http://127.0.0.1:") and live.zmq_url.startswith(
            "tcp://127.0.0.1:"
        )
        page = urllib.request.urlopen(live.url, timeout=10).read().decode("utf-8")
        assert "liftcliStart" in page and "This page needs WebGL" in page
        assert "viewer.connect()" in page
        assert os.getpgid(live.pid) == live.pid  # its own group: close() ends all of it
    finally:
        live.close()
    assert not Path(f"/proc/{live.pid}").exists()  # reaped, not a zombie
    assert not port_open(web_port) and not port_open(zmq_port)
    live.close()  # idempotent
    with pytest.raises(ProcessLookupError):
        os.killpg(live.pid, 0)  # no process of its group is left


KILLED_PARENT = r"""
import sys
sys.path.insert(0, sys.argv[1])
from conftest import BUNDLED_PROFILES
from liftcli.pipeline import plan
from liftcli.replay.meshcat_view import serve
from liftcli.replay.scene import trajectory_scene
live = serve(trajectory_scene(plan("demo", profiles_folder=BUNDLED_PROFILES)))
print(live.pid, live.url, flush=True)
sys.stdin.read()
"""


@pytest.mark.realtime
@pytest.mark.subprocess
@pytest.mark.xdist_group("live-viewer-ports")  # see tests/test_replay_live.py
@needs_proc
def test_live_server_does_not_outlive_a_killed_parent(tmp_path: Path) -> None:
    """SIGKILL leaves no handler to run: the server sees its stdin close and stops."""
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_PARENT, str(Path(__file__).parent)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        pid_text, url = proc.stdout.readline().split()
        server = int(pid_text)
        assert Path(f"/proc/{server}").exists()
    finally:
        proc.kill()
        proc.wait()
        if proc.stdin:
            proc.stdin.close()
        if proc.stdout:
            proc.stdout.close()
    deadline = time.monotonic() + 10
    while Path(f"/proc/{server}/status").exists() and time.monotonic() < deadline:
        status = Path(f"/proc/{server}/status").read_text()
        if "State:\tZ" in status:  # exited; its parent (init here) reaps it
            break
        time.sleep(0.05)
    gone = (
        not Path(f"/proc/{server}").exists()
        or "State:\tZ" in Path(f"/proc/{server}/status").read_text()
    )
    assert gone, "the meshcat server outlived the killed replay"
    port = int(url.split(":")[2].split("/")[0])
    assert not port_open(port)


@pytest.mark.subprocess
@needs_proc
def test_close_runs_from_a_signal_handler(scene: Any) -> None:
    """What replay's SIGTERM/SIGINT/SIGHUP handler does: close() inside the handler, while the
    main thread is busy elsewhere, leaves no server."""
    import signal

    live = serve(scene)
    old = signal.signal(signal.SIGUSR1, lambda *_: live.close())
    try:
        os.kill(os.getpid(), signal.SIGUSR1)
        deadline = time.monotonic() + 5
        while Path(f"/proc/{live.pid}").exists() and time.monotonic() < deadline:
            sum(range(1000))  # busy in Python: the handler runs between bytecodes
    finally:
        signal.signal(signal.SIGUSR1, old)
        live.close()
    assert not Path(f"/proc/{live.pid}").exists()
