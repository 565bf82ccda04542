"""The leaning on (and a lowering's sitting back) in every viewer, in ``review`` and in the
comfort questions: tested through the viewers' data (the scene, the meshcat page's commands
and view, the .rrd, the Foxglove topics), not through pictures."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES, copy_recording
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.comfort.records import ComfortLog, Rating, describe
from liftcli.errors import ComfortRecordError
from liftcli.replay.scene import caption_at, colour_key, phase_line
from liftcli.replay.scene_types import Caption, Figure, Plot, Scene, Span
from liftcli.replay.session import SessionEvent, session_captions

GOLDEN_LOG = Path(__file__).resolve().parent / "golden" / "comfort_log_before_lean.jsonl"
LEAN_IN_S = 3.0


def _record(folder: Path, *extra: str, lean_in: str = str(LEAN_IN_S), code: int = 0) -> Path:
    out = folder / "s.mcap"
    args = [
        *("session", "run", "demo", "--robot", "mock", "--speed", "max", "--quiet"),
        *("--lean-in", lean_in, "--profiles-dir", str(BUNDLED_PROFILES), "--out", str(out)),
        *extra,
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == code, result.stderr
    return out


@pytest.fixture(scope="module")
def lift(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A lift whose person takes 3 s to lean on (the session's clock jumps to 0 after it)."""
    return _record(tmp_path_factory.mktemp("lean-lift"))


@pytest.fixture(scope="module")
def lowering(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _record(tmp_path_factory.mktemp("lean-lower"), "--lower")


@pytest.fixture(scope="module")
def lift_scene(lift: Path) -> Scene:
    from liftcli.replay.session import read_session, session_scene

    return session_scene(read_session(lift))


# -- the scene: spans, captions, the targets ------------------------------------------------------


def test_captions_say_the_phase_the_leaning_on_in_full_and_the_clock_jump() -> None:
    found = (
        SessionEvent(-12.0, "info", "phase: approach: in contact"),
        SessionEvent(-11.9, "info", "contact verified at the start pose: chest 15 N"),  # not one
        SessionEvent(-8.0, "info", "phase: leaning on"),
        SessionEvent(-8.0, "info", "leaning on: the holder holds the start pose; target X"),
        SessionEvent(-5.0, "info", "leaned on in 3.00 s: chest 190 N; the lift starts"),
        SessionEvent(0.0, "info", "phase: beginning of lifting (C0-C1)"),
    )
    states = np.r_[np.arange(-12.0, -4.99, 0.01), np.arange(0.0, 1.0, 0.01)]
    got = session_captions(found, states)
    assert [c.t_s for c in got] == [-12.0, -8.0, -5.0, 0.0]
    assert got[0].text == "approach: in contact"
    assert got[1].text == "leaning on: the holder holds the start pose; target X"
    assert got[2].text.endswith("the lift starts (the session clock jumps to 0.00 s)")
    assert got[3].text == "beginning of lifting (C0-C1)"
    assert caption_at(got, -6.0) == got[1].text and caption_at(got, -20.0) == ""


def _scene(spans: tuple[Span, ...], captions: tuple[Caption, ...]) -> Scene:
    # phase_line reads only the spans and captions: a figure of no frames is enough
    return Scene("t", Figure.__new__(Figure), (), (), spans=spans, captions=captions)


def test_the_phase_line_within_a_span_and_outside() -> None:
    scene = _scene(
        (Span("leaning on", -8.0, -5.25, True, 2.75), Span("sitting back", 26.0, 34.0, False)),
        (Caption(-8.0, "leaning on: ..."), Caption(0.0, "rising"), Caption(26.0, "sitting")),
    )
    assert (
        phase_line(scene, -6.5, 103.4)
        == "leaning on 1.50 s of 2.75 s: chest 103 N · leaning on: ..."
    )
    assert phase_line(scene, 1.0, 200.0) == "rising"
    assert phase_line(scene, 30.0) == "sitting back 4.00 s · sitting"  # not done: no "of"
    assert scene.spans[1].label() == "sitting back, not done (8.00 s)"
    assert scene.spans[0].label() == "leaning on, 2.75 s"


def test_the_colour_key_names_the_targets_once() -> None:
    t = np.zeros(2)
    plots = (
        Plot("chest", "measured", t, t),
        Plot("chest", "lean_low", t, t),
        Plot("chest", "lean_high", t, t),
        Plot("foot_y", "sit_back", t, t),
    )
    assert colour_key(plots) == "orange: measured · green: leaning-on target, sitting-back target"


@pytest.mark.slow
def test_a_lift_scene_marks_the_leaning_on_with_its_target(lift: Path, lift_scene: Scene) -> None:
    from liftcli.replay.session import read_session
    from liftcli.session.lean import LeanTarget

    rec = read_session(lift)
    (span,) = lift_scene.spans
    took = float(rec.end["lean_s"])
    assert span.name == "leaning on" and span.done and span.took_s == took
    assert span.t_start_s == pytest.approx(-8.0) and span.t_end_s == pytest.approx(-8.0 + took)
    assert 0.5 < took <= LEAN_IN_S + 0.5
    forces = rec.keyframe_forces()
    assert forces is not None
    target = LeanTarget.of(forces[0])
    by = {(p.chart, p.series): p for p in lift_scene.plots}
    for chart, force in (("chest", target.chest_n), ("foot_y", target.foot_y_n)):
        low, high = by[(chart, "lean_low")], by[(chart, "lean_high")]
        np.testing.assert_allclose(low.t_s, [span.t_start_s, span.t_end_s])
        np.testing.assert_allclose(low.values, force - target.band_n(force))
        np.testing.assert_allclose(high.values, force + target.band_n(force))
    # the measured forces cover the phase: they rise from the contact into the band
    chest = by[("chest", "measured")]
    inside = (chest.t_s >= span.t_start_s) & (chest.t_s <= span.t_end_s)
    assert chest.values[inside][0] < 30.0
    assert abs(chest.values[inside][-1] - target.chest_n) <= target.band_n(target.chest_n)
    # the figure covers the phase, the person at the lift's start posture and the holder
    # holding the start pose
    fig = lift_scene.figure
    during = (fig.t_s >= span.t_start_s) & (fig.t_s <= span.t_end_s)
    assert during.sum() >= 100 * took - 1
    torso = fig.part("person/torso").motion
    assert torso is not None
    assert np.ptp(torso.origin_m[during], axis=0).max() < 1e-3
    assert np.ptp(fig.commanded_pose[during, :2], axis=0).max() < 2e-3
    texts = [c.text for c in lift_scene.captions]
    assert any(t.startswith("leaning on: the holder holds the start pose") for t in texts)
    assert any("the session clock jumps to 0.00 s" in t for t in texts)


@pytest.mark.slow
def test_a_lowering_scene_marks_both_ends(lowering: Path) -> None:
    from liftcli.replay.session import read_session, session_scene
    from liftcli.session.lean import SitBackTarget

    rec = read_session(lowering)
    scene = session_scene(rec)
    lean, back = scene.spans
    assert (lean.name, back.name) == ("leaning on", "sitting back") and back.done
    assert back.took_s == float(rec.end["sit_back_s"])
    assert back.t_start_s == pytest.approx(rec.duration_s)
    forces = rec.keyframe_forces()
    assert forces is not None
    target = SitBackTarget.of(forces[0])  # C0 (forces run C0..C4): the lowering's end, at the seat
    by = {(p.chart, p.series): p for p in scene.plots}
    np.testing.assert_allclose(by[("chest", "sit_back")].values, target.band_n(target.chest_n))
    chest = by[("chest", "measured")]
    at_end = chest.values[np.argmin(np.abs(chest.t_s - back.t_end_s))]
    assert at_end <= target.band_n(target.chest_n)
    assert "sitting back" in phase_line(scene, back.t_start_s + 1.0)


@pytest.mark.slow
def test_a_person_who_never_leans_on_is_drawn_to_the_stop(tmp_path: Path) -> None:
    """The phase not done: its span ends at the protective stop (not at the stop's hold after
    it), says so, and the last caption is the stop."""
    from liftcli.replay.session import read_session, session_scene

    rec = read_session(_record(tmp_path, lean_in="never", code=3))
    scene = session_scene(rec)
    (span,) = scene.spans
    stopped = rec.transfer().stopped_at_s
    assert stopped is not None
    assert not span.done and span.took_s is None and span.t_end_s == stopped
    assert span.label() == f"leaning on, not done ({stopped + 8.0:.2f} s)"
    assert scene.captions[-1].text.startswith("end: protective-stop (the person did not lean on")
    assert phase_line(scene, -1.0).startswith("leaning on 7.00 s · leaning on: the holder")


# -- meshcat: the page's clock across the jumps, the phase label, the span on the slider ----------


def test_play_times_close_the_clock_jumps() -> None:
    from liftcli.replay.meshcat_view import clock_points, play_times_s

    t = np.r_[np.arange(-10.0, -5.0, 0.01), np.arange(0.0, 2.0, 0.01)]
    play = play_times_s(t)
    assert play[0] == 0.0 and np.all(np.diff(play) > 0)
    assert play[-1] == pytest.approx(t[-1] - t[0] - (0.0 - (-5.01)) + 0.01)
    points = clock_points(t, play)
    assert len(points) == 4  # the start, either side of the jump, the end
    (a0, s0), (a1, s1), (a2, s2), (_, s3) = points
    assert (a0, s0) == (0.0, -10.0) and s1 == pytest.approx(-5.01) and s2 == 0.0
    assert a2 - a1 == pytest.approx(0.01) and s3 == pytest.approx(1.99)
    uniform = np.arange(0.0, 5.0, 0.01)  # no jump: play time is session time from its start
    np.testing.assert_allclose(play_times_s(uniform), uniform)
    assert len(clock_points(uniform, play_times_s(uniform))) == 2


@pytest.mark.slow
def test_the_page_keys_each_frame_at_its_own_play_time(lift_scene: Scene) -> None:
    """The animation's keys follow the frames' session time with the jumps closed, so a seek to
    a session time shows that time's figure (the keys were the frame numbers at the mean rate:
    after the leaning on's jump the figure ran up to 2.9 s ahead of the clock)."""
    from liftcli.replay.meshcat_view import (
        decode_html_commands,
        page_view,
        play_times_s,
        render_html,
    )

    fig = lift_scene.figure
    commands = decode_html_commands(render_html(lift_scene))
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    clip = clips["/meshcat/liftcli/person/torso"]
    (track,) = [t for t in clip["tracks"] if t["name"] == ".position"]
    keys_s = np.asarray(track["times"], float) / clip["fps"]
    np.testing.assert_allclose(keys_s, play_times_s(fig.t_s), atol=1e-4)
    view = page_view(lift_scene)
    assert view["play_s"] == pytest.approx(keys_s[-1], abs=1e-3)
    # session time 12.5 through the page's clock points lands on the figure's frame at 12.5
    points = np.array(view["clock"])
    at = float(np.interp(12.5, points[:, 1], points[:, 0]))
    i = int(np.argmin(np.abs(keys_s - at)))
    assert fig.t_s[i] == pytest.approx(12.5, abs=0.011)
    values = np.asarray(track["values"], float).reshape(-1, 3)
    np.testing.assert_allclose(values[i, :2], fig.legs.hip_m[i], atol=1e-5)
    (span,) = view["spans"]
    assert span["name"] == "leaning on" and span["took_s"] == lift_scene.spans[0].took_s
    assert view["captions"][0][1].startswith("approach")
    assert len(view["chest_n"]) == fig.n_frames


@pytest.mark.subprocess  # node runs the page's script
@pytest.mark.skipif(shutil.which("node") is None, reason="node is not on PATH")
def test_the_page_opened_in_the_leaning_on_says_so(lift_scene: Scene, tmp_path: Path) -> None:
    """``#t=-6.5`` opens the page in the leaning on: the clock says the session's time, the
    label the phase, how far in and the chest force (as ``phase_line`` says it), and the span
    is marked over the slider."""
    from test_replay_meshcat import run_page_script

    from liftcli.replay.meshcat_view import page_view

    # an animation of no end (1e9 s): the page's seek is never clamped to it
    got = run_page_script(lift_scene, tmp_path, "#t=-6.5", webgl=True, duration_s=1e9)
    view = page_view(lift_scene)
    points = np.array(view["clock"])
    assert got["seeks"][0] == pytest.approx(float(np.interp(-6.5, points[:, 1], points[:, 0])))
    assert got["clock"] == "t = -6.50 s"
    fig = lift_scene.figure
    i = int(np.argmin(np.abs(fig.t_s - -6.5)))
    expected = phase_line(lift_scene, -6.5, float(fig.chest_force.chest_n[i]))
    assert f"{got['span']} {got['caption']}" == expected
    assert got["span"].startswith("leaning on 1.50 s of ")
    assert 'title="leaning on, ' in got["strip"] and "width:" in got["strip"]


# -- rerun ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_the_rrd_holds_the_phase_text_and_the_targets(lift_scene: Scene, tmp_path: Path) -> None:
    import pyarrow as pa
    from rerun.chunk import RrdReader

    from liftcli.replay.rerun_view import TIMELINE, save_rrd

    path = save_rrd(lift_scene, tmp_path / "lift.rrd")
    rows: dict[str, list[Any]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path not in ("/phase", "/plots/chest/lean_low") or chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            col = rb.column(name)
            if name == TIMELINE:
                col = col.cast(pa.int64())
            rows.setdefault(f"{chunk.entity_path} {name}", []).extend(col.to_pylist())
    texts = [t[0] for t in rows["/phase TextDocument:text"]]
    assert texts == [c.text for c in lift_scene.captions]
    np.testing.assert_allclose(
        np.array(rows[f"/phase {TIMELINE}"]) * 1e-9, [c.t_s for c in lift_scene.captions]
    )
    (span,) = lift_scene.spans
    np.testing.assert_allclose(
        np.array(rows[f"/plots/chest/lean_low {TIMELINE}"]) * 1e-9, [span.t_start_s, span.t_end_s]
    )
    (bp,) = RrdReader(path).blueprints()
    names = set()
    for chunk in RrdReader(path).stream(store=bp).to_chunks():
        rb = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in rb.schema.names:
            names.add(rb.column("ViewBlueprint:display_name")[0][0].as_py())
    assert {"phase", "figure", "events", "colours"} <= names


# -- Foxglove ------------------------------------------------------------------------------------


@pytest.mark.slow
def test_the_foxglove_scene_says_the_phase_over_the_figure(lift: Path, lift_scene: Scene) -> None:
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap.reader import make_reader

    from liftcli.replay import foxglove_view as foxglove
    from liftcli.replay.session import read_session

    start_ns = int(read_session(lift).session["start_wall_ns"])
    texts: list[tuple[float, str]] = []
    with lift.open("rb") as fh:
        for _, _, msg in make_reader(fh).iter_messages(topics=[foxglove.TOPIC_FIGURE_MOVING]):
            update = SceneUpdate.FromString(msg.data)
            (entity,) = [e for e in update.entities if e.id == foxglove.PHASE_ENTITY]
            assert entity.frame_id == foxglove.FIGURE_FRAME and entity.frame_locked
            text = entity.texts[0].text if entity.texts else ""
            texts.append(((msg.log_time - start_ns) * 1e-9, text))
    (span,) = lift_scene.spans
    during = [x for t, x in texts if span.t_start_s <= t <= span.t_end_s]
    assert during and all(x.startswith("leaning on ") for x in during)
    assert during[0].startswith("leaning on 0.00 s of ")  # the phase's first state is kept
    assert any(" · leaning on: the holder holds the start pose" in x for x in during)
    after = [x for t, x in texts if t >= 0.0]
    assert after[0] == "beginning of lifting (C0-C1)"
    before = [x for t, x in texts if t < span.t_start_s]
    assert before[0].startswith("approach")


# -- review --------------------------------------------------------------------------------------


def _transfer(
    lean_s: float | None, sit_back_s: float | None = None, direction: str = "lift"
) -> Any:
    from liftcli.replay.session import GoSummary, LeanSummary, TransferSummary

    lean = None if lean_s is None else LeanSummary(True, lean_s)
    return TransferSummary(
        "completed", "", "", "lift", None, None, GoSummary("not asked", "not asked"),
        direction=direction, lean=lean, sit_back_s=sit_back_s,
    )  # fmt: skip


def test_review_sets_two_sessions_leaning_on_side_by_side() -> None:
    from liftcli.cli.review import transfer_phase_lines
    from liftcli.replay.review import transfer_phases

    a, b = _transfer(2.75), _transfer(1.2)
    assert transfer_phases(a, b) == {
        "lean": {"a": 2.75, "b": 1.2, "a_minus_b": 1.55},
        "sit_back": {"a": None, "b": None, "a_minus_b": None},
    }
    assert transfer_phases(a, None) is None  # a trajectory has no leaning on
    assert transfer_phase_lines(a, b) == ["leaning on (A | B): 2.75 s | 1.20 s, A - B +1.55 s"]
    low = _transfer(2.0, 2.5, "lower")
    assert transfer_phase_lines(low, _transfer(None)) == [
        "leaning on (A | B): 2.00 s | not recorded",
        "sitting back (A | B): 2.50 s | a lift (none)",
    ]


def test_review_of_two_sessions_says_each_ones_end_approach_and_go() -> None:
    """`review compare A B` showed A's end, approach and go only: B's, given the go in advance
    on a link robot, read as A's, not asked on the mock."""
    from types import SimpleNamespace

    from liftcli.cli.review import _review_notes
    from liftcli.replay.session import GoSummary, TransferSummary

    a = _transfer(1.5)
    b = TransferSummary(
        "completed", "", "", "lift", None, None, GoSummary("given in advance (--yes)", "given")
    )
    review = SimpleNamespace(transfer=a, reference_transfer=b, notes=[], comfort=None,
                             reference_comfort=None, has_lift=True)  # fmt: skip
    lines = _review_notes(review, None)  # type: ignore[arg-type]
    assert lines[0] == "end (A): completed in the lift"
    assert lines[1].startswith("approach (A): ") and lines[2].startswith("go (A): ")
    assert lines[3] == "end (B): completed in the lift"
    assert lines[5].startswith("go (B): given in advance (--yes)")
    assert lines[6].startswith("leaning on (A | B): 1.50 s | ")


@pytest.mark.slow
def test_review_compare_and_history_show_each_sessions_leaning_on(
    lift: Path, lowering: Path, tmp_path: Path, profiles_dir: Path
) -> None:
    result = CliRunner().invoke(app, ["review", "compare", str(lift), str(lift), "--json"])
    assert result.exit_code == 0, result.stderr
    ref = json.loads(result.stdout)["reference"]
    took = ref["session"]["lean"]["took_s"]
    assert ref["transfer_phases_s"]["lean"] == {"a": took, "b": took, "a_minus_b": 0.0}
    text = CliRunner().invoke(app, ["review", "compare", str(lift), str(lift)]).stdout
    assert f"leaning on (A | B): {took:.2f} s | {took:.2f} s, A - B +0.00 s" in text
    logs = tmp_path / "logs"
    copy_recording(lift, logs / "demo" / "a.mcap")
    copy_recording(lowering, logs / "demo" / "b.mcap")
    args = ["review", "history", "demo", "--profiles-dir", str(profiles_dir), "--logs-dir"]
    result = CliRunner().invoke(app, [*args, str(logs), "--json"])
    assert result.exit_code == 0, result.stderr
    lifts = {Path(x["path"]).name: x for x in json.loads(result.stdout)["lifts"]}
    assert lifts["a.mcap"]["lean_s"] == took and lifts["a.mcap"]["sit_back_s"] is None
    assert lifts["b.mcap"]["lean_s"] > 0 and lifts["b.mcap"]["sit_back_s"] > 0
    table = CliRunner().invoke(app, [*args, str(logs), "--width", "100"]).stdout
    assert "leaned on" in table and f"{took:.2f} s" in table


# -- the comfort question: recorded with the rating, old records readable ------------------------


def test_a_rating_made_before_the_question_reads_as_not_asked(profiles_dir: Path) -> None:
    """The golden log was written by liftcli before the leaning-on question (no ``lean``
    member): it verifies, reads as not asked, says nothing of it, and a new rating with the
    answer chains after it; both read back."""
    log = ComfortLog(profiles_dir, "demo")
    shutil.copyfile(GOLDEN_LOG, log.path)
    (old,) = log.entries()
    assert isinstance(old.body, Rating) and old.body.lean is None
    assert describe(old.body) == "overall 7/10; chest: C1-C2 less; armpits: right"
    import dataclasses

    new = dataclasses.replace(old.body, overall=8, lean="waited", note="")
    entry = log.rate(new, by="nurse-b")
    assert entry.supersedes == 1 and entry.prev == old.sha256
    first, second = log.entries()
    assert first == old  # never rewritten
    assert GOLDEN_LOG.read_bytes() in log.path.read_bytes()
    assert isinstance(second.body, Rating) and second.body.lean == "waited"
    assert describe(second.body).endswith("; leaning on: kept waiting")
    assert json.loads(log.path.read_text().splitlines()[1])["body"]["lean"] == "waited"


def test_a_lean_answer_that_is_not_one_is_a_damaged_log(profiles_dir: Path) -> None:
    from liftcli.comfort import records

    body = json.loads(GOLDEN_LOG.read_text())["body"] | {"lean": "sideways"}
    line = records._line(
        1, "rating", "2026-12-24T01:43:13Z", "nurse-a", None, records.GENESIS, body
    )
    log = ComfortLog(profiles_dir, "demo")
    log.path.write_bytes(line + b"\n")
    with pytest.raises(ComfortRecordError, match="line 1 is not a comfort record"):
        log.entries()


@pytest.mark.slow
def test_review_rate_records_the_leaning_on_and_review_shows_it(
    lift: Path, tmp_path: Path, profiles_dir: Path
) -> None:
    rec = copy_recording(lift, tmp_path / "r.mcap")
    base = ["review", "rate", str(rec), "--overall", "6", "--profiles-dir", str(profiles_dir)]
    bad = CliRunner().invoke(app, [*base, "--lean", "slow"])
    assert bad.exit_code == 2 and "leaning on: 'slow' is not one of" in bad.stderr
    assert not (profiles_dir / "demo.comfort.jsonl").exists()
    result = CliRunner().invoke(app, [*base, "--lean", "Rushed", "--by", "nurse-a"])
    assert result.exit_code == 0, result.stderr
    assert "overall 6/10; chest: right; armpits: right; leaning on: rushed" in result.stdout
    review = CliRunner().invoke(app, ["review", str(rec), "--profiles-dir", str(profiles_dir)])
    assert "comfort: overall 6/10; chest: right; armpits: right; leaning on: rushed" in (
        review.stdout
    )
    doc = json.loads(
        CliRunner()
        .invoke(app, ["review", str(rec), "--json", "--profiles-dir", str(profiles_dir)])
        .stdout
    )
    assert doc["rating"]["lean"] == "rushed"
    assert doc["rating"]["text"].endswith("; leaning on: rushed")
    # the viewers' rating event says it too
    from liftcli.replay.session import read_session, session_rating, session_scene, with_rating

    r = read_session(rec)
    scene = with_rating(session_scene(r), r, session_rating(r, profiles_dir))
    assert any(
        e.text.startswith("comfort: ") and "leaning on: rushed" in e.text for e in scene.events
    )
