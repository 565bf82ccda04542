"""Draw the figure of a :class:`~liftcli.replay.scene_types.Scene` in meshcat, animated.

Two outputs from the same list of meshcat commands (``set_object``, ``set_transform``,
``set_animation``, lowered by meshcat's own classes and packed with msgpack as meshcat does):

* :func:`save_html`: one self-contained HTML file that plays offline. meshcat 0.3.2's
  ``Visualizer.static_html()`` asks a running meshcat server for its scene and returns the
  viewer's ``main.min.js`` inlined with each command as a ``fetch("data:...")``. liftcli builds
  the same page without starting a server: it inlines the same ``main.min.js`` from the
  installed meshcat package and replays the same msgpack commands, decoded synchronously (no
  ``fetch``, so they apply in order). The page loads nothing from the network.
* :func:`serve`: a live meshcat server (a subprocess, as meshcat starts it) holding the scene;
  the caller prints its address and closes it.

meshcat has no per-frame colour or visibility track that its Python API exposes, only
position, quaternion and scale; so the chest-force arrow exists in three colours (below 80 %
of the limit, near it, above it) and the frame's colour is the one not scaled to nothing, and
the out-of-reach marker is shown the same way.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from string import Template
from typing import Any

import numpy as np

from liftcli.errors import InputError, LiftError, MissingDependencyError, Remedy
from liftcli.replay.figure import (
    FORCE_NEAR_RGB,
    FORCE_OK_RGB,
    FORCE_OVER_RGB,
    FORCE_UNKNOWN_RGB,
    NEAR_LIMIT_FRACTION,
    quaternion_xyzw_about_z,
)
from liftcli.replay.scene_types import Ball, Capsule, ForceArrow, Motion, Rgb, Scene, Slab

ROOT = ("meshcat", "liftcli")
MAX_FRAMES = 6000  # longer recordings are decimated evenly (a 10-minute lift at 10 Hz)
FLOAT32_EXT = 0x17  # meshcat's msgpack extension code for a Float32Array
HIDDEN_SCALE = 1e-6  # three.js cannot scale by zero; this is invisible
ARROW_SHAFT_FRACTION = 0.8
ARROW_RADIUS_M = 0.016


def _meshcat() -> Any:
    try:
        with warnings.catch_warnings():
            # meshcat 0.3.2 imports pyzmq's deprecated zmq.eventloop.ioloop: not ours to fix
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat
            import meshcat.commands
            import meshcat.geometry
            import meshcat.path
            import meshcat.transformations
    except ImportError:
        raise MissingDependencyError("meshcat", "viewer") from None
    return meshcat


@dataclass(frozen=True)
class _Lowered:
    """A command already lowered to meshcat's dict form (what ``Visualizer.window.send`` wants)."""

    data: dict[str, Any]

    def lower(self) -> dict[str, Any]:
        return self.data


def frame_indices(n: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Indices of the frames animated: all of them, or evenly spread if there are too many."""
    if n <= max_frames:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max_frames)).astype(np.int64))


def _hex(rgb: Rgb) -> int:
    return (rgb[0] << 16) | (rgb[1] << 8) | rgb[2]


def _material(mc: Any, rgb: Rgb, opacity: float = 1.0) -> Any:
    return mc.geometry.MeshLambertMaterial(color=_hex(rgb), opacity=opacity)


def _y_onto(tf: Any, direction: np.ndarray) -> np.ndarray:
    """A 4x4 rotation taking +y (the axis of a three.js cylinder) onto ``direction``."""
    d = direction / np.linalg.norm(direction)
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, d)
    s, c = float(np.linalg.norm(axis)), float(y @ d)
    if s < 1e-12:
        return np.eye(4) if c > 0 else tf.rotation_matrix(math.pi, [1.0, 0.0, 0.0])
    return tf.rotation_matrix(math.atan2(s, c), axis / s)


def _shape_commands(mc: Any, path: tuple[str, ...], shapes: tuple[Any, ...], ghost: bool) -> list:
    """set_object and set_transform commands for the static shapes of one part."""
    tf = mc.transformations
    geo = mc.geometry
    out = []
    opacity = 0.35 if ghost else 1.0
    for i, s in enumerate(shapes):
        p = mc.path.Path((*path, f"s{i}"))
        if isinstance(s, Capsule):
            a, b = np.array(s.start_m), np.array(s.end_m)
            length = float(np.linalg.norm(b - a))
            mat = _material(mc, s.rgb, opacity)
            if length > 0:
                out.append(mc.commands.SetObject(geo.Cylinder(length, s.radius_m), mat, p))
                m = tf.translation_matrix(0.5 * (a + b)) @ _y_onto(tf, b - a)
                out.append(mc.commands.SetTransform(m, p))
            # the caps are children of the cylinder's group, whose frame has its axis on +y
            for j, along in enumerate((-0.5 * length, 0.5 * length)):
                q = p.append(f"cap{j}")
                out.append(mc.commands.SetObject(geo.Sphere(s.radius_m), mat, q))
                out.append(mc.commands.SetTransform(tf.translation_matrix([0, along, 0]), q))
        elif isinstance(s, Ball):
            out.append(
                mc.commands.SetObject(geo.Sphere(s.radius_m), _material(mc, s.rgb, opacity), p)
            )
            out.append(mc.commands.SetTransform(tf.translation_matrix(s.centre_m), p))
        elif isinstance(s, Slab):
            box = geo.Box([2 * h for h in s.half_size_m])
            out.append(mc.commands.SetObject(box, _material(mc, s.rgb, opacity), p))
            out.append(mc.commands.SetTransform(tf.translation_matrix(s.centre_m), p))
    return out


def _arrow_commands(mc: Any, path: tuple[str, ...], rgb: Rgb) -> list:
    """A unit arrow along +x: shaft and cone; the animation scales it to the force."""
    tf = mc.transformations
    geo = mc.geometry
    mat = _material(mc, rgb)
    shaft, cone = mc.path.Path((*path, "shaft")), mc.path.Path((*path, "cone"))
    to_x = _y_onto(tf, np.array([1.0, 0.0, 0.0]))
    head = 1.0 - ARROW_SHAFT_FRACTION
    return [
        mc.commands.SetObject(geo.Cylinder(ARROW_SHAFT_FRACTION, ARROW_RADIUS_M), mat, shaft),
        mc.commands.SetTransform(
            tf.translation_matrix([0.5 * ARROW_SHAFT_FRACTION, 0, 0]) @ to_x, shaft
        ),
        mc.commands.SetObject(
            geo.Cylinder(head, radiusTop=0.0, radiusBottom=2.5 * ARROW_RADIUS_M), mat, cone
        ),
        mc.commands.SetTransform(
            tf.translation_matrix([ARROW_SHAFT_FRACTION + 0.5 * head, 0, 0]) @ to_x, cone
        ),
    ]


def _track(name: str, jstype: str, frames: np.ndarray, values: np.ndarray) -> dict[str, Any]:
    """A three.js keyframe track: ``times`` (frame numbers) and flat ``values``.

    Both go as msgpack extension 0x17 (a little-endian Float32Array), the encoding meshcat uses
    for its mesh arrays; three.js's ``AnimationClip.parse`` takes ``times``/``values`` as well as
    meshcat's ``keys`` list, and this packs thousands of frames in milliseconds.
    """
    import umsgpack

    return {
        "name": f".{name}",
        "type": jstype,
        "times": umsgpack.Ext(FLOAT32_EXT, np.ascontiguousarray(frames, dtype="<f4").tobytes()),
        "values": umsgpack.Ext(FLOAT32_EXT, np.ascontiguousarray(values, dtype="<f4").tobytes()),
    }


def _scale_for(mask: np.ndarray) -> np.ndarray:
    s = np.where(mask, 1.0, HIDDEN_SCALE)
    return np.column_stack([s, s, s])


def scene_commands(scene: Scene, max_frames: int = MAX_FRAMES) -> tuple[list, float]:
    """All meshcat commands for the figure, and the animation's frame rate (frames per s).

    The animation's key ``time`` is the frame number; ``fps`` turns it into lift time.
    """
    mc = _meshcat()
    tf = mc.transformations
    fig = scene.figure
    keys = _keys(fig.t_s, max_frames)
    root = mc.path.Path(ROOT)
    commands: list = [
        mc.commands.Delete(root),
        # The robot frame is y-up; meshcat's world is z-up: turn y onto z.
        mc.commands.SetTransform(tf.rotation_matrix(math.pi / 2, [1.0, 0.0, 0.0]), root),
    ]
    animations = []
    for part in fig.parts:
        path = (*ROOT, *part.path.split("/"))
        commands += _shape_commands(mc, path, part.shapes, ghost=part.path == "holder/commanded")
        if part.motion is not None:
            animations.append(
                _clip("/".join(("", *path)), _motion_tracks(part.motion, keys), keys.fps)
            )
    arrow_commands, arrow_animations = _chest_force_commands(mc, fig.chest_force, keys)
    commands += arrow_commands
    animations += arrow_animations
    commands.append(
        _Lowered(
            {
                "type": "set_animation",
                "animations": animations,
                "options": {"play": True, "repetitions": 1},
                "path": "",
            }
        )
    )
    return commands, keys.fps


@dataclass(frozen=True)
class _Keys:
    """The figure's frames the animation keeps: their indices, their key numbers (frames of
    play time at ``fps``), the rate, and each kept frame's play time (s from the start)."""

    idx: np.ndarray
    frames: np.ndarray
    fps: float
    play_s: np.ndarray


JUMP_FACTOR = 5.0  # an interval this many times the usual one is the session clock jumping


def play_times_s(t_s: np.ndarray) -> np.ndarray:
    """Each frame's time in the animation (s from its first frame): its session time, with
    every jump of the session clock closed up to one usual sample interval.

    The session clock jumps forward where no time passed for the person: from the operator's
    go to the leaning on, and from the moment the person has leaned on to the lift's zero. A
    replay that played those seconds would hold a still figure for them, as if the holder had
    waited; the page's clock shows the session time all the same (:func:`clock_points`).
    """
    t = np.asarray(t_s, dtype=float)
    if len(t) < 2:
        return np.zeros(len(t))
    dt = np.diff(t)
    usual = float(np.median(dt))
    if usual > 0:
        dt = np.where(dt > JUMP_FACTOR * usual, usual, dt)
    return np.concatenate([[0.0], np.cumsum(dt)])


def clock_points(t_s: np.ndarray, play_s: np.ndarray) -> list[list[float]]:
    """(play time, session time) at the ends of every stretch between the clock's jumps: the
    page maps one onto the other linearly between them (for its clock and for ``#t=``)."""
    if len(t_s) == 0:
        return [[0.0, 0.0]]
    offset = np.asarray(t_s, float) - np.asarray(play_s, float)
    cut = np.flatnonzero(np.abs(np.diff(offset)) > 1e-6)
    ends = np.unique(np.concatenate([[0, len(t_s) - 1], cut, cut + 1]))
    return [[round(float(play_s[i]), 4), round(float(t_s[i]), 4)] for i in ends]


def _keys(t_s: np.ndarray, max_frames: int) -> _Keys:
    idx = frame_indices(len(t_s), max_frames)
    play = play_times_s(t_s[idx])
    span = float(play[-1]) if len(play) > 1 else 0.0
    fps = (len(idx) - 1) / span if span > 0 else 1.0
    # uniform frames give whole key numbers, 0 ... n - 1, as before the jumps were closed
    return _Keys(idx, play * fps, fps, play)


def _motion_tracks(m: Motion, keys: _Keys) -> list[dict[str, Any]]:
    """A moving part's tracks: where it is, how it is turned, and (for a stretched or a
    sometimes hidden part) its scale."""
    idx, frames = keys.idx, keys.frames
    pos = np.column_stack([m.origin_m[idx], np.zeros(len(idx))])
    tracks = [
        _track("position", "vector3", frames, pos),
        _track("quaternion", "quaternion", frames, quaternion_xyzw_about_z(m.angle_rad[idx])),
    ]
    if m.stretch is not None or m.visible is not None:
        scale = np.ones((len(idx), 3))
        if m.stretch is not None:
            s = m.stretch[idx]
            scale[:, 0] = np.where(np.abs(s) > HIDDEN_SCALE, s, HIDDEN_SCALE)
        if m.visible is not None:
            scale *= _scale_for(m.visible[idx])
        tracks.append(_track("scale", "vector3", frames, scale))
    return tracks


_FORCE_COLOURS = {
    "ok": FORCE_OK_RGB,
    "near": FORCE_NEAR_RGB,
    "over": FORCE_OVER_RGB,
    "unknown": FORCE_UNKNOWN_RGB,
}


def _chest_force_commands(
    mc: Any, arrow: ForceArrow, keys: _Keys
) -> tuple[list, list[dict[str, Any]]]:
    """The chest-force arrow: one node moved, turned and stretched along the force, holding
    one arrow per colour class, each shown (scale 1) only in its class's frames."""
    idx, frames, fps = keys.idx, keys.frames, keys.fps
    path = (*ROOT, "chest_force")
    vec = arrow.vector_m[idx]
    length = np.hypot(vec[:, 0], vec[:, 1])
    angle = np.arctan2(vec[:, 1], vec[:, 0])
    ones = np.ones(len(idx))
    stretch = np.column_stack([np.maximum(length, HIDDEN_SCALE), ones, ones])
    tracks = [
        _track("position", "vector3", frames, arrow.origin_m[idx]),
        _track("quaternion", "quaternion", frames, quaternion_xyzw_about_z(angle)),
        _track("scale", "vector3", frames, stretch),
    ]
    commands: list = []
    animations = [_clip("/".join(("", *path)), tracks, fps)]
    for name, mask in _force_classes(arrow.chest_n[idx], arrow.limit_n).items():
        sub = (*path, name)
        commands += _arrow_commands(mc, sub, _FORCE_COLOURS[name])
        animations.append(
            _clip("/".join(("", *sub)), [_track("scale", "vector3", frames, _scale_for(mask))], fps)
        )
    return commands, animations


def _force_classes(chest: np.ndarray, limit_n: float | None) -> dict[str, np.ndarray]:
    """Each frame's colour class of the chest force against its limit."""
    if limit_n is None:
        return {"unknown": np.isfinite(chest)}  # no limit: one colour, as the figure's
    ratio = chest / limit_n
    return {
        "ok": ratio < NEAR_LIMIT_FRACTION,
        "near": (ratio >= NEAR_LIMIT_FRACTION) & (ratio <= 1.0),
        "over": ratio > 1.0,
    }


def _clip(path: str, tracks: list[dict[str, Any]], fps: float) -> dict[str, Any]:
    return {"path": path, "clip": {"fps": fps, "name": "default", "tracks": tracks}}


def _packed(commands: list) -> list[bytes]:
    import umsgpack

    return [umsgpack.packb(c.lower()) for c in commands]


def _main_min_js() -> str:
    mc = _meshcat()
    path = Path(mc.__file__).parent / "viewer" / "dist" / "main.min.js"
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:  # a broken meshcat install
        raise MissingDependencyError(
            f"meshcat's viewer ({path}: {exc.strerror})", "viewer"
        ) from None


# The page's HTML, CSS and JS are package data (liftcli/replay/meshcat_page/): page.html around
# the view, the time bar and the WebGL message; page.css; page.js, the page's own script (WebGL
# check, side view, time bar, #t=SECONDS), whose ``liftcliStart(feed)`` gives the viewer its
# commands: offline.js replays those inlined in the page, live.js takes meshcat's websocket.
# page.html and offline.js are string.Template texts ($name); the values are escaped here.
PAGE_FILES = "meshcat_page"
COMMANDS_START = "var liftcliCommands = ["


def page_view(scene: Scene, max_frames: int = MAX_FRAMES) -> dict[str, Any]:
    """What the page's script needs: the figure's extent in the sagittal plane (m, robot
    frame) for the side view; the lift's start and length (s) and the animation's length
    (``play_s``: the session's jumps forward closed) for the time bar, with the points that
    map play time onto session time (``clock``); the session's phase in words from each
    caption's time on, the spans it marks (the leaning on, the sitting back) and the chest
    force of every frame animated (N, whole; null where unknown)."""
    fig = scene.figure
    x0, x1, y0, y1 = fig.bounds_m() if fig.n_frames else (0.0, 1.0, 0.0, 1.0)
    t0 = float(fig.t_s[0]) if fig.n_frames else 0.0
    keys = _keys(fig.t_s, max_frames)
    chest = fig.chest_force.chest_n[keys.idx]
    return {
        "x0": round(x0, 4),
        "x1": round(x1, 4),
        "y0": round(y0, 4),
        "y1": round(y1, 4),
        "t0_s": t0,
        "duration_s": scene.duration_s,
        "play_s": round(float(keys.play_s[-1]), 4) if len(keys.play_s) else 0.0,
        "fps": keys.fps,
        "clock": clock_points(fig.t_s[keys.idx], keys.play_s),
        "captions": [[round(c.t_s, 4), c.text] for c in scene.captions],
        "spans": [
            {
                "name": s.name,
                "t0_s": round(s.t_start_s, 4),
                "t1_s": round(s.t_end_s, 4),
                "took_s": s.took_s if s.done else None,
                "label": _escape(s.label()),
            }
            for s in scene.spans
        ],
        "chest_n": [round(float(f)) if math.isfinite(f) else None for f in chest],
    }


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def comfort_label(scene: Scene) -> str:
    """The person's rating of the lift (the scene's comfort event, ``replay/comfort.py``), or
    why none is shown; "" for a scene without one (a plan, an unrated lift)."""
    from liftcli.replay.comfort import RATING_EVENT_PREFIX

    said = [e.text for e in scene.events if e.text.startswith(RATING_EVENT_PREFIX)]
    return said[-1] if said else ""


def page_file(name: str) -> str:
    """One of the page's files (``meshcat_page/NAME``, package data beside this module)."""
    from importlib import resources

    try:
        return (resources.files("liftcli.replay") / PAGE_FILES / name).read_text(encoding="utf-8")
    except OSError as exc:  # a broken install
        raise LiftError(
            f"liftcli's meshcat page is missing from this install ({PAGE_FILES}/{name}: "
            f"{exc.strerror or exc}); reinstall liftcli"
        ) from None


def _fragment(name: str) -> str:
    """A CSS or JS file's text as the page holds it: without the file's last newline."""
    return page_file(name).removesuffix("\n")


def legend_text() -> str:
    """What the figure's marks mean, in the page's corner: the chest arrow's length and
    colours, its gauge, the commanded outline (docs/replay.md), from the figure's own figures."""
    from liftcli.replay.figure import ARROW_M_PER_N, GAUGE_TICK_N, NEAR_LIMIT_FRACTION

    near = f"{NEAR_LIMIT_FRACTION:.0%}"
    return (
        f"chest force: the arrow, {ARROW_M_PER_N * 1000:g} mm per N; green under {near} of "
        "the limit, amber up to it, red over it (blue: no limit known). White rod: its gauge, "
        f"a tick every {GAUGE_TICK_N:g} N, amber at {near}, red at the limit. Faint outline: "
        "where the holder is commanded (the compensated pose)."
    )


def _page(scene: Scene, max_frames: int, *, viewer: str, start: str) -> str:
    """page.html filled in: every value is escaped for where it goes, and a placeholder left
    unfilled (or a stray ``$``) is a KeyError or ValueError, never a page with a hole."""
    title = _escape(scene.title)
    label = comfort_label(scene)
    # the rating under the title, for the whole replay (rerun puts it in the event log)
    comfort = f'<br><span id="liftcli-comfort">{_escape(label)}</span>' if label else ""
    # "</" never in the script: a caption's text could otherwise end it
    view = json.dumps(page_view(scene, max_frames), ensure_ascii=True).replace("</", "<\\/")
    return Template(page_file("page.html")).substitute(
        title=title,
        comfort=comfort,
        legend=_escape(legend_text()),
        style=_fragment("page.css"),
        viewer=viewer,
        view=view,
        script=_fragment("page.js"),
        start=start,
    )


def render_html(scene: Scene, max_frames: int = MAX_FRAMES) -> str:
    """One self-contained page: meshcat's viewer inlined, the scene's commands, no network.

    It opens on a side view of the sagittal plane with a play button and a time slider at the
    bottom; ``#t=12.5`` in its address opens it paused at lift time 12.5 s. Where the browser
    has no WebGL it says so in words instead of showing an empty page.
    """
    commands, _ = scene_commands(scene, max_frames)
    # base64 in double quotes: nothing in it needs escaping in a script
    encoded = ",\n".join(f'"{base64.b64encode(b).decode("ascii")}"' for b in _packed(commands))
    # main.min.js holds no "</script>" (a test checks); keep it that way if meshcat changes.
    return _page(
        scene,
        max_frames,
        viewer=f"<script>\n{_main_min_js()}\n</script>",
        start=Template(_fragment("offline.js")).substitute(commands=encoded),
    )


def live_page_html(scene: Scene, max_frames: int = MAX_FRAMES) -> str:
    """The live server's page: the same view, bar and WebGL message as :func:`render_html`,
    meshcat's viewer loaded from the server and the scene from its websocket."""
    return _page(
        scene,
        max_frames,
        viewer='<script src="main.min.js"></script>',
        start=_fragment("live.js"),
    )


def decode_html_commands(html: str) -> list[dict[str, Any]]:
    """The commands a page written by :func:`render_html` replays, Float32Arrays as numpy."""
    import umsgpack

    start = html.index(COMMANDS_START) + len(COMMANDS_START)
    end = html.index("];", start)
    items = [s.strip().strip('"') for s in html[start:end].split(",") if s.strip()]
    return [_unext(umsgpack.unpackb(base64.b64decode(s))) for s in items]


def _unext(obj: Any) -> Any:
    import umsgpack

    if isinstance(obj, dict):
        return {k: _unext(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_unext(v) for v in obj]
    if isinstance(obj, umsgpack.Ext) and obj.type == FLOAT32_EXT:
        return np.frombuffer(obj.data, dtype="<f4")
    return obj


def save_html(
    scene: Scene, path: Path, max_frames: int = MAX_FRAMES, *, force: bool = False
) -> Path:
    """Write the page to ``path`` (.html) with :mod:`liftcli.fileio`: complete or not at all,
    mode 0600, over an existing file only with ``force``."""
    from liftcli import fileio

    if path.suffix.lower() not in (".html", ".htm"):
        raise InputError(
            Remedy("save", path, "{option} {value}"),
            ": use a .html file name for the meshcat viewer",
        )
    if path.parent and not path.parent.is_dir():
        raise InputError(
            Remedy("save", path, "{option} {value}"), f": folder {path.parent} does not exist"
        )
    fileio.create_file(path, render_html(scene, max_frames), force=force)
    return path


# The live server is liftcli/replay/meshcat_server.py, a child process (its docstring has the
# protocol: the page on stdin, two address lines on stdout, an exit when stdin closes); this
# module starts it, talks to it over zmq and ends it, its whole process group.
SERVER_START_S = 30.0  # meshcat's import and two port searches; a loaded machine is slow
REPLY_TIMEOUT_MS = 20_000  # one command's round trip to the server


class LiveView:
    """A running meshcat server holding a scene, on 127.0.0.1 only; ``close()`` stops it.

    ``close()`` may be called from a signal handler, more than once, and after the server died
    on its own: it never blocks for long (a few seconds at worst) and never raises.
    """

    def __init__(self, proc: Any, url: str, zmq_url: str, stderr: Any) -> None:
        import zmq

        self.url = url
        self.zmq_url = zmq_url
        self._proc = proc
        self._stderr = stderr
        self._closed = False
        self._context = zmq.Context()
        self._socket = self._context.socket(zmq.REQ)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.RCVTIMEO, REPLY_TIMEOUT_MS)
        self._socket.setsockopt(zmq.SNDTIMEO, REPLY_TIMEOUT_MS)
        self._socket.connect(zmq_url)

    @property
    def pid(self) -> int:
        """The server process's id (also its process group's: nothing else is in it)."""
        return int(self._proc.pid)

    def send(self, command: Any) -> None:
        """One meshcat command, as meshcat's ``ViewerWindow.send`` sends it."""
        import umsgpack

        data = command.lower()
        self._request([data["type"].encode(), data["path"].encode(), umsgpack.packb(data)])

    def static_html(self) -> str:
        """meshcat's own static export of what the server holds."""
        return self._request([b"get_scene"]).decode("utf-8")

    def _request(self, frames: list[bytes]) -> bytes:
        import zmq

        try:
            self._socket.send_multipart(frames)
            return bytes(self._socket.recv())
        except zmq.ZMQError as exc:
            raise LiftError(f"the meshcat server at {self.url} did not answer: {exc}") from None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self._socket.close(linger=0)
            self._context.term()
        proc = self._proc
        with contextlib.suppress(OSError, ValueError):
            proc.stdin.close()  # the server's cue to stop
        _end_group(proc)
        for stream in (proc.stdout, self._stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _end_group(proc: Any) -> None:
    """Stop the server and anything it started (its process group): SIGTERM, then SIGKILL
    after a second; reap it. Waits by polling with ``select`` as the clock, not
    ``Popen.wait(timeout)``: that sleeps through ``time.sleep``, which a signal handler's
    caller (or a test) may have replaced, and blocks on a lock the interrupted code may hold."""
    import signal

    for sig, wait_s in ((signal.SIGTERM, 1.0), (signal.SIGKILL, 2.0)):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        if _reaped(proc, wait_s):
            break
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)  # a grandchild left in the group, if any


def _reaped(proc: Any, timeout_s: float) -> bool:
    import select
    import time

    deadline = time.monotonic() + timeout_s
    while proc.poll() is None:
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        select.select([], [], [], min(0.01, left))
    return True


def _server_path() -> str:
    """The server's file, run by its path (``python -P FILE``: see its docstring)."""
    from liftcli.replay import meshcat_server

    return str(Path(meshcat_server.__file__).resolve())


def _start_server(page: str) -> LiveView:
    import selectors
    import subprocess
    import sys
    import tempfile
    import time

    stderr = tempfile.TemporaryFile()  # noqa: SIM115 (the LiveView owns it and closes it)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-u", "-P", _server_path()],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=stderr,
            start_new_session=True,  # its own process group: close() ends all of it
        )
    except OSError as exc:
        stderr.close()
        raise LiftError(f"could not start the meshcat server: {exc.strerror}") from None
    stdin, stdout = proc.stdin, proc.stdout
    assert stdin is not None and stdout is not None  # both are pipes
    got = b""
    try:
        data = page.encode("utf-8")
        stdin.write(b"%d\n" % len(data) + data)
        stdin.flush()
        deadline = time.monotonic() + SERVER_START_S
        with selectors.DefaultSelector() as sel:
            sel.register(stdout, selectors.EVENT_READ)
            # raw reads: a buffered readline would take both lines and leave select waiting
            while got.count(b"\n") < 2 and time.monotonic() < deadline:
                if sel.select(timeout=max(0.0, deadline - time.monotonic())):
                    chunk = os.read(stdout.fileno(), 4096)
                    if not chunk:
                        break
                    got += chunk
    except BaseException:
        _end_group(proc)
        stderr.close()
        raise
    lines = got.decode("utf-8", "replace").splitlines()
    urls = dict(line.split("=", 1) for line in lines if "=" in line)
    if "zmq_url" not in urls or "web_url" not in urls:
        _end_group(proc)
        stderr.seek(0)
        why = stderr.read().decode("utf-8", "replace").strip().splitlines()
        stderr.close()
        raise LiftError(
            "could not start the meshcat server: "
            + (why[-1] if why else f"no address within {SERVER_START_S:g} s")
        )
    return LiveView(proc, urls["web_url"], urls["zmq_url"], stderr)


def serve(scene: Scene, max_frames: int = MAX_FRAMES) -> LiveView:
    """Start a meshcat server on 127.0.0.1 with the scene loaded; the caller prints ``url`` and
    closes it (``close()``, or ``with serve(...) as live:``)."""
    _meshcat()  # refuse early, with the install hint, without meshcat
    commands, _ = scene_commands(scene, max_frames)
    live = _start_server(live_page_html(scene, max_frames))
    try:
        for command in commands:
            live.send(command)
    except BaseException:
        live.close()
        raise
    return live
