"""Foxglove: the 3-D figure in a finished recording, the /limits topic, the shipped layout.

Everything is read back from a real mock session with the ``mcap`` library and its Protobuf
decoder (the schemas stored in the file, not liftcli's classes), as Foxglove reads it.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES, copy_recording

from liftcli.recording import schemas
from liftcli.replay import foxglove_view as foxglove
from liftcli.replay.figure import ARROW_M_PER_N, force_colors
from liftcli.replay.scene_types import Ball, Capsule, Slab
from liftcli.replay.session import read_session, session_scene
from liftcli.session.request import SessionRequest
from liftcli.session.runner import run_session

LAYOUT = Path(foxglove.__file__).resolve().parents[1] / "data" / "foxglove-layout.json"
TITLE_KEYS = ("foxglovePanelTitle", "lichtblickPanelTitle")  # a panel's title in a layout


@pytest.fixture(scope="module")
def recording(
    demo_session: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """The demo's 15 s session at --speed max (recorded once per run: conftest's demo_session)."""
    return copy_recording(demo_session[0], tmp_path_factory.mktemp("fox") / "lift.mcap")


@pytest.fixture(scope="module")
def decoded(recording: Path) -> dict[str, list[tuple[int, Any]]]:
    """{topic: [(log time ns, message)]}, decoded with the schemas in the file."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with recording.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, message, proto in reader.iter_decoded_messages(log_time_order=True):
            out[channel.topic].append((message.log_time, proto))
    return dict(out)


@pytest.fixture(scope="module")
def schema_names(recording: Path) -> dict[str, str]:
    from mcap.reader import make_reader

    with recording.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}


def _transforms(decoded: dict[str, list[tuple[int, Any]]]) -> list[tuple[int, Any]]:
    """Every FrameTransform in the file, from FrameTransform and FrameTransforms topics."""
    out = []
    for messages in decoded.values():
        for t, msg in messages:
            name = msg.DESCRIPTOR.full_name
            if name == "foxglove.FrameTransform":
                out.append((t, msg))
            elif name == "foxglove.FrameTransforms":
                out.extend((t, tf) for tf in msg.transforms)
    return out


# -- the layout ---------------------------------------------------------------------------------


def _panel_ids(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panel_ids(node["first"]) + _panel_ids(node["second"])


def _field(message: Any, path: str) -> Any:
    """``message.a.b`` by field names, failing on a name the schema does not have."""
    value = message
    for name in path.split("."):
        assert name in value.DESCRIPTOR.fields_by_name, f"{value.DESCRIPTOR.full_name}: no {name}"
        value = getattr(value, name)
    return value


@pytest.mark.slow
def test_the_layout_names_only_topics_and_fields_a_recording_has(
    decoded: dict[str, list[tuple[int, Any]]], schema_names: dict[str, str]
) -> None:
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    config = layout["configById"]
    assert sorted(_panel_ids(layout["layout"])) == sorted(config)
    kinds = defaultdict(list)
    for panel_id, panel in config.items():
        kinds[panel_id.split("!")[0]].append(panel)
    assert {"3D", "Plot", "RosOut"} <= set(kinds)

    plotted = set()
    for panel in kinds["Plot"]:
        for entry in panel["paths"]:
            topic, _, field = entry["value"].partition(".")
            assert topic in decoded, f"layout plots {topic}, which the recording lacks"
            values = [_field(msg, field) for _, msg in decoded[topic]]
            assert all(isinstance(v, float) and math.isfinite(v) for v in values), entry
            plotted.add(entry["value"])
    for axis in ("x_m", "y_m", "alpha_deg"):  # setpoint against measured
        assert {f"/setpoint.{axis}", f"/state.{axis}"} <= plotted
    forces = {f"/state.{f}" for f in ("chest_n", "armpit_n", "foot_x_n", "foot_y_n")}
    limits = {f"/limits.{f[0]}" for f in schemas.LIMITS_FIELDS}
    assert forces | limits <= plotted

    # every panel's title, under the keys Foxglove and Lichtblick read (neither reads any other)
    for panel_id, panel in config.items():
        title = panel.get("foxglovePanelTitle")
        assert isinstance(title, str) and title, panel_id
        assert panel.get("lichtblickPanelTitle") == title, panel_id
        assert not [k for k in panel if k.endswith("anelTitle") and k not in TITLE_KEYS], panel_id

    (three_d,) = kinds["3D"]
    frames = {tf.child_frame_id for _, tf in _transforms(decoded)}
    frames |= {tf.parent_frame_id for _, tf in _transforms(decoded)}
    assert three_d["followTf"] in frames
    for topic in three_d["topics"]:
        assert schema_names.get(topic) == "foxglove.SceneUpdate", topic
    # every SceneUpdate topic of the recording is shown
    assert {t for t, s in schema_names.items() if s == "foxglove.SceneUpdate"} == set(
        three_d["topics"]
    )
    # the figure's own frames are hidden: Foxglove would draw each one's axes and a line from
    # it to its parent (eight lines fanning out of the robot's base, across the figure); the
    # measured chest holder's frame (/tf) stays shown
    hidden = {
        key.removeprefix("frame:")
        for key, value in three_d["transforms"].items()
        if value.get("visible") is False
    }
    figure_frames = {
        tf.child_frame_id
        for topic in (foxglove.TOPIC_FIGURE_FRAME, foxglove.TOPIC_FIGURE_TF)
        for _, msg in decoded[topic]
        for tf in msg.transforms
    }
    assert hidden == figure_frames
    assert schemas.HOLDER_FRAME not in hidden
    # ... as its axes only: the line from a frame to its parent (the robot's origin on the
    # floor, a yellow line up across the person to the holder) is not drawn
    assert three_d["scene"]["transforms"]["lineWidth"] == 0
    # the session's events, and the person's comfort (a sidecar's topic, liftcli/replay/comfort)
    logs = {panel["topicToRender"]: panel for panel in kinds["RosOut"]}
    assert set(logs) == {"/events", "/comfort"}
    assert schema_names["/events"] == "foxglove.Log" and decoded["/events"]


# -- the scene ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_every_entity_hangs_on_a_frame_whose_chain_reaches_the_robot(
    decoded: dict[str, list[tuple[int, Any]]],
) -> None:
    parent: dict[str, str] = {}
    for _, tf in _transforms(decoded):
        assert parent.setdefault(tf.child_frame_id, tf.parent_frame_id) == tf.parent_frame_id
    assert schemas.ROBOT_FRAME not in parent  # the root
    entities = [
        e
        for topic in (foxglove.TOPIC_FIGURE_SCENE, foxglove.TOPIC_FIGURE_MOVING)
        for _, update in decoded[topic]
        for e in update.entities
    ]
    assert entities
    for entity in entities:
        assert entity.frame_locked and entity.lifetime.seconds == entity.lifetime.nanos == 0
        frame, hops = entity.frame_id, 0
        assert frame in parent, f"entity {entity.id}: frame {frame} is not in the transforms"
        while frame != schemas.ROBOT_FRAME:
            frame, hops = parent[frame], hops + 1
            assert hops < 10
    assert len(decoded[foxglove.TOPIC_FIGURE_SCENE]) == 1  # the static geometry, once


@pytest.mark.slow
def test_the_scene_is_the_replay_figure_part_by_part(
    recording: Path, decoded: dict[str, list[tuple[int, Any]]]
) -> None:
    figure = session_scene(read_session(recording)).figure
    (static,) = [u for _, u in decoded[foxglove.TOPIC_FIGURE_SCENE]]
    by_id = {e.id: e for e in static.entities}
    moving_ids = {e.id for _, u in decoded[foxglove.TOPIC_FIGURE_MOVING] for e in u.entities}
    for part in figure.parts:
        assert part.path in by_id or part.path in moving_ids, part.path
        if part.path not in by_id:
            continue
        entity = by_id[part.path]
        caps = sum(isinstance(s, Capsule) for s in part.shapes)
        balls = sum(isinstance(s, Ball) for s in part.shapes)
        assert len(entity.cubes) == sum(isinstance(s, Slab) for s in part.shapes)
        assert len(entity.spheres) == balls + 2 * caps
        assert len(entity.cylinders) <= caps
        if part.motion is None:
            assert entity.frame_id == foxglove.FIGURE_FRAME
        else:  # its own frame, or that of a part that moves exactly as it does
            host = figure.part(entity.frame_id).motion
            assert host is not None
            assert np.array_equal(host.origin_m, part.motion.origin_m)
            assert np.array_equal(host.angle_rad, part.motion.angle_rad)
    assert foxglove.FORCE_ENTITY in moving_ids


@pytest.mark.slow
def test_frames_move_at_the_reduced_rate_and_follow_the_figure(
    recording: Path, decoded: dict[str, list[tuple[int, Any]]]
) -> None:
    tfs = decoded[foxglove.TOPIC_FIGURE_TF]
    states = decoded[schemas.TOPIC_STATE]
    times = np.array([t for t, _ in tfs], dtype=np.int64)
    gaps_s = np.diff(times) * 1e-9
    # FIGURE_RATE_HZ from the 100 Hz states, the postures and the last state besides; the one
    # longer gap is the session clock's own jump forward to the lift once the person leaned on
    # (no state falls in it either)
    period_s = 1.0 / foxglove.FIGURE_RATE_HZ
    state_ns = np.array([t for t, _ in states], dtype=np.int64)
    (jumps,) = np.nonzero(gaps_s > period_s + 1e-6)
    assert len(jumps) == 1
    i = int(jumps[0])
    inside = state_ns[(state_ns > times[i]) & (state_ns < times[i + 1])]
    state_gaps_s = np.diff(np.r_[times[i], inside, times[i + 1]]) * 1e-9
    assert state_gaps_s.max() >= gaps_s[i] - period_s
    gaps_s = np.delete(gaps_s, i)
    assert (gaps_s > 0).all() and (gaps_s <= period_s + 1e-6).all()
    assert np.mean(np.isclose(gaps_s, 1.0 / foxglove.FIGURE_RATE_HZ, atol=1e-6)) > 0.9
    assert len(tfs) <= len(states) / 3
    assert tfs[-1][0] == states[-1][0]
    # the calf's frame at its last message: the replay figure's calf at that time
    rec = read_session(recording)
    figure = session_scene(rec).figure
    start_ns = int(rec.session["start_wall_ns"])
    t_last = (tfs[-1][0] - start_ns) * 1e-9
    i = int(np.argmin(np.abs(figure.t_s - t_last)))
    calf = figure.part("person/calf").motion
    assert calf is not None
    (tf,) = [tf for tf in tfs[-1][1].transforms if tf.child_frame_id == "person/calf"]
    assert tf.parent_frame_id == foxglove.FIGURE_FRAME
    assert tf.translation.x == pytest.approx(calf.origin_m[i, 0], abs=2e-4)
    assert tf.translation.y == pytest.approx(calf.origin_m[i, 1], abs=2e-4)
    assert 2 * math.atan2(tf.rotation.z, tf.rotation.w) == pytest.approx(
        calf.angle_rad[i], abs=1e-3
    )


@pytest.mark.slow
def test_tf_is_kept_at_the_figures_instants_and_state_at_every_cycle(
    recording: Path, decoded: dict[str, list[tuple[int, Any]]]
) -> None:
    """A clean finish thins /tf (a copy of /state's pose) to the figure's instants and the
    first and last state; every /state stays, and each /tf kept is its state's pose."""
    states = dict(decoded[schemas.TOPIC_STATE])
    tf = decoded[schemas.TOPIC_TF]
    figure = [t for t, _ in decoded[foxglove.TOPIC_FIGURE_TF]]
    state_ns = sorted(states)
    assert [t for t, _ in tf] == sorted({*figure, state_ns[0], state_ns[-1]})
    assert len(tf) < len(states) / 5 and len(states) > 2000  # 100 Hz for the whole session
    for t, msg in tf:
        st = states[t]
        assert msg.parent_frame_id == schemas.ROBOT_FRAME
        assert msg.child_frame_id == schemas.HOLDER_FRAME
        assert (msg.translation.x, msg.translation.z) == (st.x_m, st.y_m)
        assert 2 * math.degrees(math.atan2(msg.rotation.y, msg.rotation.w)) == pytest.approx(
            st.alpha_deg, abs=1e-9
        )


def test_without_the_figure_every_tf_is_kept() -> None:
    from liftcli.recording.compaction import thinned_tf
    from liftcli.recording.mcapio import RawMessage

    msgs = [RawMessage(topic, t, t, 0, b"") for t in range(5) for topic in ("/state", "/tf")]
    assert thinned_tf(msgs, []) == msgs
    scene = [RawMessage(foxglove.TOPIC_FIGURE_TF, 2, 2, 0, b"")]
    assert [m.log_time_ns for m in thinned_tf(msgs, scene) if m.topic == "/tf"] == [0, 2, 4]
    assert [m for m in thinned_tf(msgs, scene) if m.topic == "/state"] == msgs[::2]


@pytest.mark.slow
def test_a_seek_to_a_posture_shows_that_posture(
    recording: Path, decoded: dict[str, list[tuple[int, Any]]]
) -> None:
    # Foxglove shows, at a seek, each topic's last message at or before that time: every
    # posture (C0 ... C4) has its own figure frame, at the first state at or after it, and the
    # arrow there is that state's chest force (at C0 the force steps up from the approach's
    # preload: the frame before C0 would show the preload)
    meta = read_session(recording).session
    start_ns = int(meta["start_wall_ns"])
    postures = [start_ns + round(k["t_s"] * 1e9) for k in json.loads(meta["keyframes"])]
    assert len(postures) == 5
    assert foxglove.keyframe_log_ns(meta, start_ns) == postures
    state_ns = np.array([t for t, _ in decoded[schemas.TOPIC_STATE]], dtype=np.int64)
    chest = {t: s.chest_n for t, s in decoded[schemas.TOPIC_STATE]}
    for topic in (foxglove.TOPIC_FIGURE_TF, foxglove.TOPIC_FIGURE_MOVING):
        times = {t for t, _ in decoded[topic]}
        for posture in postures:
            first = int(state_ns[np.searchsorted(state_ns, posture)])
            assert first in times, (topic, (posture - start_ns) * 1e-9)
    moving = dict(decoded[foxglove.TOPIC_FIGURE_MOVING])
    for posture in postures:
        first = int(state_ns[np.searchsorted(state_ns, posture)])
        (entity,) = [e for e in moving[first].entities if e.id == foxglove.FORCE_ENTITY]
        (arrow,) = entity.arrows
        length = arrow.shaft_length + arrow.head_length
        assert length == pytest.approx(max(chest[first], 0.0) * ARROW_M_PER_N, abs=3e-4)


def test_keyframe_times_tolerate_missing_or_bad_metadata() -> None:
    assert foxglove.keyframe_log_ns({}, 5) == []
    assert foxglove.keyframe_log_ns({"keyframes": "not json"}, 5) == []
    assert foxglove.keyframe_log_ns({"keyframes": '{"t_s": 1}'}, 5) == []
    bad = '[{"t_s": 1.5}, {"t_s": "x"}, {"t_s": NaN}, 3, {"t_s": true}]'
    assert foxglove.keyframe_log_ns({"keyframes": bad}, 5) == [1_500_000_005]


def test_decimation_keeps_the_samples_at_the_postures() -> None:
    times = np.arange(0, 1_000_000_000, 10_000_000, dtype=np.int64)  # 1 s at 100 Hz
    plain = foxglove._decimated(times, 25.0)
    assert plain.tolist() == [*range(0, 100, 4), 99]
    kept = foxglove._decimated(times, 25.0, [15_000_000, 480_000_000, 500_000_000, 2_000_000_000])
    # 15 ms: the sample at 20 ms (index 2); 480 ms: index 48, already kept; 500 ms: index 50;
    # past the end: none
    assert kept.tolist() == sorted({*plain.tolist(), 2, 50})


def test_the_figure_frame_puts_the_sagittal_plane_upright() -> None:
    qx, qy, qz, qw = foxglove.FIGURE_IN_ROBOT_XYZW
    # rotate the figure's (x, y, 0) into the robot frame: (x, 0, y), as /tf puts the holder
    v = np.array([0.3, 1.1, 0.0])
    u = np.array([qx, qy, qz])
    rotated = v + 2 * np.cross(u, np.cross(u, v) + qw * v)
    assert rotated == pytest.approx([0.3, 0.0, 1.1])


@pytest.mark.slow
def test_the_chest_force_arrow_is_scaled_and_coloured_against_its_limit(
    recording: Path, decoded: dict[str, list[tuple[int, Any]]]
) -> None:
    limit = json.loads(read_session(recording).session["safety_limits"])["chest_n"]
    states = decoded[schemas.TOPIC_STATE]
    chest_at = {t: s.chest_n for t, s in states}
    checked = 0
    for t, update in decoded[foxglove.TOPIC_FIGURE_MOVING]:
        (entity,) = [e for e in update.entities if e.id == foxglove.FORCE_ENTITY]
        chest = chest_at[t]
        (kv,) = entity.metadata
        assert kv.value == f"{chest:.0f} N (limit {limit:.0f} N)"
        if chest <= 0:
            continue
        (arrow,) = entity.arrows
        assert arrow.shaft_length + arrow.head_length == pytest.approx(
            chest * ARROW_M_PER_N, abs=3e-4
        )
        rgb = force_colors(np.array([chest]), limit)[0]
        got = [round(c * 255) for c in (arrow.color.r, arrow.color.g, arrow.color.b)]
        assert got == rgb.tolist()
        checked += 1
    assert checked > 100


@pytest.mark.slow
def test_limits_are_plottable_from_the_start_to_the_end(
    recording: Path, decoded: dict[str, list[tuple[int, Any]]]
) -> None:
    meta = read_session(recording).session
    want = json.loads(meta["safety_limits"])
    limits = decoded[schemas.TOPIC_LIMITS]
    assert len(limits) == 2
    (t0, first), (t1, last) = limits
    assert t0 == int(meta["start_wall_ns"])
    assert t1 == max(t for msgs in decoded.values() for t, _ in msgs)
    for msg in (first, last):
        assert msg.chest_n == want["chest_n"] and msg.armpit_n == want["armpit_n"]
        assert msg.chest_floor_n == want["chest_floor_n"]
        assert msg.force_floor_n == -5.0


def test_shapes_become_primitives_of_the_right_size() -> None:
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity

    entity = SceneEntity()
    foxglove.add_shapes(
        entity,
        [
            Capsule((0.0, 0.0, 0.0), (0.0, 0.5, 0.0), 0.05, (10, 20, 30)),
            Ball((1.0, 2.0, 3.0), 0.1, (0, 0, 0)),
            Slab((0.5, 0.0, 0.0), (0.5, 0.02, 0.04), (255, 255, 255)),
        ],
    )
    (cyl,) = entity.cylinders
    assert (cyl.size.x, cyl.size.y, cyl.size.z) == pytest.approx((0.1, 0.1, 0.5))
    assert (cyl.pose.position.x, cyl.pose.position.y) == pytest.approx((0.0, 0.25))
    # the cylinder's axis (+z) turned onto +y: a quarter turn about -x
    q = cyl.pose.orientation
    assert (q.x, q.y, q.z, q.w) == pytest.approx((-math.sqrt(0.5), 0, 0, math.sqrt(0.5)), abs=1e-4)
    assert len(entity.spheres) == 3
    assert entity.spheres[2].size.x == pytest.approx(0.2)
    (cube,) = entity.cubes
    assert (cube.size.x, cube.size.y, cube.size.z) == pytest.approx((1.0, 0.04, 0.08))
    assert cube.color.a == 1.0 and cyl.color.r == pytest.approx(10 / 255)


@pytest.mark.slow
def test_a_recovered_recording_gets_the_figure_of_what_was_kept(tmp_path: Path) -> None:
    import functools

    import liftcli.recording.writer as writer
    from liftcli.recording.mcapio import scan
    from liftcli.recording.recovery import recover

    out = tmp_path / "raw.mcap"
    with pytest.MonkeyPatch.context() as mp:  # the crash-safe file, as a crash leaves it
        mp.setattr(
            writer, "SessionRecorder", functools.partial(writer.SessionRecorder, compact=False)
        )
        run_session(
            SessionRequest(
                "demo", profiles_folder=BUNDLED_PROFILES, duration_s=15.0, speed="max", out=out
            )
        )
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    report = recover(cut, scene=foxglove.scene_from_recording)
    found = scan(report.out)
    states = [m for m in found.messages if m.topic == schemas.TOPIC_STATE]
    assert report.kept_total == sum(report.kept.values())
    assert foxglove.TOPIC_FIGURE_TF not in report.kept  # the figure is not "kept" data
    tfs = [m for m in found.messages if m.topic == foxglove.TOPIC_FIGURE_TF]
    every = round(100.0 / foxglove.FIGURE_RATE_HZ)  # the states are at 100 Hz
    assert len(tfs) >= len(states) // every and tfs[-1].log_time_ns == states[-1].log_time_ns
    assert {foxglove.TOPIC_FIGURE_SCENE, foxglove.TOPIC_FIGURE_MOVING} <= set(found.channels)


def test_the_vectorised_arrow_turn_is_the_shortest_rotation() -> None:
    rng = np.random.default_rng(3)
    vectors = np.vstack([rng.normal(size=(50, 3)), [[-2.0, 0, 0], [0, 0, 0.5], [3.0, 0, 0]]])
    for v, q in zip(vectors, foxglove._x_onto(vectors), strict=True):
        assert q == pytest.approx(foxglove.quaternion_from_to((1, 0, 0), v), abs=1e-12) or (
            v[1] == v[2] == 0 and v[0] < 0  # opposite: any half turn about an axis ⟂ x
        )
        x, y, z, w = q
        u = np.array([x, y, z])
        turned = np.array([1.0, 0, 0]) + 2 * np.cross(
            u, np.cross(u, [1.0, 0, 0]) + w * np.array([1.0, 0, 0])
        )
        assert turned == pytest.approx(v / np.linalg.norm(v), abs=1e-9)
