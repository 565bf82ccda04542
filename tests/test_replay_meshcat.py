"""The meshcat adapter: one self-contained page holding the animation for every frame."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES

from liftcli.errors import InputError
from liftcli.pipeline import plan
from liftcli.replay.meshcat_view import (
    FLOAT32_EXT,
    _main_min_js,
    _meshcat,
    decode_html_commands,
    frame_indices,
    render_html,
    save_html,
    serve,
)
from liftcli.replay.scene import trajectory_scene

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
