"""Recordings that end before the lift (issue 18, finding 12): a refused go, an approach that
stopped, a stop on the approach's first cycle, a robot that never answered. ``review`` and
``replay`` read them: the approach, the go and the stop, as recorded.

The sessions run on the mock at ``--speed max`` through the runner, as ``session run`` does; a
"link" robot here is the mock under the link's name (the runner asks for the go by the robot's
kind), as in ``tests/test_transfer.py``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, assert_bad_input
from mock_as_link import MockAsLink
from typer.testing import CliRunner

import liftcli.robot.factory as factory
from liftcli.cli.app import app
from liftcli.errors import LiftError
from liftcli.recording.writer import SessionRecorder
from liftcli.replay.foxglove_view import scene_from_recording
from liftcli.robot.interface import Flag, RobotState
from liftcli.robot.mock import MockConfig, MockRobot
from liftcli.robot.person import PersonModel
from liftcli.session.request import SessionRequest
from liftcli.session.runner import run_session


def invoke(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


def _run(out: Path, build: Callable[..., MockRobot] | None = None, **kw: Any) -> Path:
    """One session on the mock (built by ``build``, under the name ``kw["robot_kind"]``)."""
    req = SessionRequest(
        **{
            "profile_id": "demo",
            "profiles_folder": BUNDLED_PROFILES,
            "duration_s": 15.0,
            "speed": "max",
            "out": out,
            **kw,
        }
    )
    with pytest.MonkeyPatch.context() as mp:
        if build is not None:
            mp.setitem(factory.BUILDERS, req.robot_kind, build)
        run_session(req, confirm=lambda question: False)  # a go, if asked, is refused
    assert out.is_file()
    return out


def _mock(cls: type[MockRobot]) -> Callable[[factory.RobotRequest], MockRobot]:
    def build(req: factory.RobotRequest) -> MockRobot:
        person = PersonModel(req.trajectory, req.robot)
        return cls(req.robot, person, req.clock_s, config=MockConfig(seed=req.seed))

    return build


class _FaultOnEnable(MockRobot):
    """Reports a fault from the first state after ENABLE: the approach stops on its first
    cycle, before its first setpoint (the state of that cycle and the stop's are recorded)."""

    enabled = False

    def enable(self) -> None:
        super().enable()
        self.enabled = True

    def read_state(self) -> RobotState:
        state = super().read_state()
        if not self.enabled:
            return state
        return dataclasses.replace(state, flags=state.flags | Flag.FAULT)


class _SilentOnEnable(MockRobot):
    """Stops answering at ENABLE: the session records no state at all."""

    enabled = False

    def enable(self) -> None:
        super().enable()
        self.enabled = True

    def read_state(self) -> RobotState:
        if self.enabled:
            raise LiftError("the link went quiet")
        return super().read_state()


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("prelift")


@pytest.fixture(scope="module")
def refused(root: Path) -> Path:
    link = "socket://127.0.0.1:9"  # a link robot: the session asks for the go
    return _run(root / "refused.mcap", _mock(MockAsLink), robot_kind="link", link=link)


@pytest.fixture(scope="module")
def early(root: Path) -> Path:
    """The person sits 300 mm closer than planned: the approach stops before its search."""
    return _run(root / "early.mcap", faults=("early-contact:300",))


@pytest.fixture(scope="module")
def first_cycle(root: Path) -> Path:
    return _run(root / "first-cycle.mcap", _mock(_FaultOnEnable))


@pytest.fixture(scope="module")
def silent(root: Path) -> Path:
    return _run(root / "silent.mcap", _mock(_SilentOnEnable))


@pytest.fixture(scope="module")
def lifted(root: Path) -> Path:
    return _run(root / "lifted.mcap", rate_hz=50.0)  # a whole lift, in half the cycles


def _end(path: Path) -> dict[str, Any]:
    from liftcli.recording.metadata import METADATA_END, check_metadata
    from liftcli.recording.reader import open_recording

    return check_metadata(METADATA_END, open_recording(path).metadata(METADATA_END), path)


# -- review ----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_review_of_a_refused_go_shows_the_approach_the_go_and_the_end(refused: Path) -> None:
    result = invoke("review", str(refused))
    assert result.exit_code == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == f"{refused}: session, lift (seat to saddle), 15 s planned"
    approach = _end(refused)["approach"]
    assert lines[1] == (
        "  end: go-refused at the operator's go: the operator's go was refused (not confirmed)"
        " after 0.0 s: nothing was lifted; the holder rests at the chest, disabled"
    )
    assert lines[2] == (
        f"  approach: done in {approach['duration_s']:.2f} s, in contact: chest "
        f"{approach['contact_chest_n']:.1f} N once the contact had settled, "
        f"{approach['contact_error_mm']:+.1f} mm from the lift's start pose in x; peak chest "
        f"force {approach['peak_chest_n']:.1f} N"
    )
    assert lines[3] == "  go: refused after 0.0 s"
    assert lines[4] == "  leaning on: not reached"
    assert lines[5].startswith("  lift: not begun (the session ended at the operator's go)")
    assert len(lines) == 6 and "per lift phase" not in result.stdout  # no table of nothing


def test_review_of_a_stopped_approach_shows_the_stop_and_its_reason(early: Path) -> None:
    result = invoke("review", str(early))
    assert result.exit_code == 0, result.stderr
    end = _end(early)
    lines = result.stdout.splitlines()
    assert lines[1].startswith(
        f"  end: protective-stop in the approach at t = {end['stopped_at_s']:.2f} s "
        "(approach-early-contact): the chest force reached"
    )
    assert "closer to the robot than the plan expects" in lines[1]
    peak = end["approach"]["peak_chest_n"]
    took = end["approach"]["duration_s"]
    assert lines[2] == (
        f"  approach: stopped after {took:.2f} s, no contact; peak chest force {peak:.1f} N"
    )
    assert lines[3] == "  go: not asked (simulated robot)"
    assert lines[4] == "  leaning on: not reached"
    assert lines[5].startswith("  lift: not begun (the session ended in the approach)")


def _key_paths(doc: Any, prefix: str = "") -> set[str]:
    if isinstance(doc, dict):
        out = {prefix}
        for k, v in doc.items():
            out |= _key_paths(v, f"{prefix}/{k}")
        return out
    if isinstance(doc, list):  # the keys of the objects it holds (notes are texts)
        inner = [_key_paths(v, f"{prefix}[]") for v in doc if isinstance(v, dict | list)]
        return {prefix}.union(*inner)
    return {prefix}


@pytest.mark.slow  # over 0.3 s of CPU
def test_review_json_before_the_lift_has_the_keys_of_a_lift(
    refused: Path, early: Path, lifted: Path
) -> None:
    docs = {}
    for name, path in (("refused", refused), ("early", early), ("lifted", lifted)):
        result = invoke("review", str(path), "--json")
        assert result.exit_code == 0, result.stderr
        docs[name] = json.loads(result.stdout)
    keys = _key_paths(docs["lifted"])
    assert _key_paths(docs["refused"]) == keys and _key_paths(docs["early"]) == keys
    session = docs["refused"]["session"]
    assert session == {
        "outcome": "go-refused",
        "reason_code": "go-refused",
        "reason": session["reason"],
        "ended_in": "go",
        "stopped_at_s": None,
        "lift_reached": False,
        "approach": session["approach"],
        "go": {
            "status": "refused",
            "recorded": "refused",
            "wait_s": 0.01,
        },  # the wait: the answer is taken on the next cycle, one period on
        "lean": {"leaned_on": None, "took_s": None},  # not reached
        "sit_back_s": None,  # a lowering's end
    }
    recorded = _end(refused)["approach"]  # as recorded, from_mm_deg aside
    assert session["approach"] == {k: v for k, v in recorded.items() if k != "from_mm_deg"}
    stop = docs["early"]["session"]
    assert stop["ended_in"] == "approach" and stop["reason_code"] == "approach-early-contact"
    assert stop["stopped_at_s"] < 0 and stop["approach"]["contact_chest_n"] is None
    assert stop["go"]["status"] == "not asked"
    # nothing of a lift that did not happen: every phase and tracking figure is null
    for doc in (docs["refused"], docs["early"]):
        assert all(v is None for p in doc["phases"] for k, s in p.items()
                   if isinstance(s, dict) for v in s.values())  # fmt: skip
        assert all(v is None for e in doc["tracking_error"].values() for v in e.values())
    lift = docs["lifted"]["session"]
    assert lift["ended_in"] == "lift" and lift["lift_reached"] and lift["outcome"] == "completed"
    assert lift["approach"]["outcome"] == "contact"
    assert lift["lean"]["leaned_on"] is True and 0.5 <= lift["lean"]["took_s"] <= 4.5


@pytest.mark.slow  # over 0.3 s of CPU
def test_review_compare_of_a_session_without_a_lift_is_one_line(
    refused: Path, early: Path, lifted: Path
) -> None:
    line = assert_bad_input(invoke("review", "compare", str(refused), str(lifted)))
    assert line == (
        f"liftcli: error: {refused}: no lift to compare: the session ended at the operator's "
        "go (go-refused), before its lift"
    )
    line = assert_bad_input(invoke("review", "compare", str(lifted), str(early)))
    assert f"{early}: no lift to compare: the session ended in the approach" in line
    line = assert_bad_input(invoke("review", str(lifted), "--reference", str(early)))
    assert f"{early}: no lift to compare" in line
    line = assert_bad_input(invoke("review", str(early), "--reference", str(lifted)))
    assert f"{early}: no lift to compare with {lifted}" in line


# -- the first approach cycle, and no state at all -------------------------------------------------


def test_a_stop_on_the_first_approach_cycle_is_a_session_recording(first_cycle: Path) -> None:
    """No setpoint was sent (the approach stopped on its first cycle): still a liftcli
    session recording, which review and replay read."""
    from liftcli.replay.session import read_session

    rec = read_session(first_cycle)
    assert len(rec.setpoint.t_s) == 0 and len(rec.state.t_s) > 0
    result = invoke("review", str(first_cycle))
    assert result.exit_code == 0, result.stderr
    assert "  end: protective-stop in the approach at t = " in result.stdout
    assert "(robot-fault)" in result.stdout
    assert "  approach: stopped after 0.00 s, no contact" in result.stdout
    doc = json.loads(invoke("review", str(first_cycle), "--json").stdout)
    assert doc["session"]["ended_in"] == "approach" and not doc["session"]["lift_reached"]


def test_replay_of_a_stop_on_the_first_approach_cycle(first_cycle: Path, tmp_path: Path) -> None:
    out = tmp_path / "first.html"
    result = invoke("replay", str(first_cycle), "--viewer", "meshcat", "--out", str(out))
    assert result.exit_code == 0, result.stderr
    assert result.stdout.startswith(f"wrote {out} (meshcat, ")
    assert result.stdout.endswith("; no lift: protective-stop in the approach)\n")
    assert out.is_file()


def test_replay_of_a_session_with_no_state_says_what_it_holds(silent: Path, tmp_path: Path) -> None:
    out = tmp_path / "silent.html"
    line = assert_bad_input(invoke("replay", str(silent), "--viewer", "meshcat", "--out", str(out)))
    assert line.startswith(
        f"liftcli: error: {silent}: no /state messages, nothing to draw: the session ended in "
        "the approach before the robot reported a state (protective-stop: during the approach: "
        "the robot stopped answering: the link went quiet); the recording holds "
    )
    assert "/events and " in line and " /limits messages and the session's metadata" in line
    assert not out.exists()
    result = invoke("review", str(silent))  # and the review reads it
    assert result.exit_code == 0, result.stderr
    assert "(robot-error): during the approach: the robot stopped answering" in result.stdout


# -- replay ----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_replay_of_a_refused_go_draws_the_approach(refused: Path, tmp_path: Path) -> None:
    from liftcli.replay.session import read_session, session_scene

    out = tmp_path / "refused.html"
    result = invoke("replay", str(refused), "--viewer", "meshcat", "--out", str(out))
    assert result.exit_code == 0, result.stderr
    assert result.stdout.endswith("; no lift: go-refused at the operator's go)\n")
    rec = read_session(refused)
    scene = session_scene(rec)
    assert scene.figure.n_frames == len(rec.state.t_s)
    assert scene.title.endswith("(go-refused at the operator's go)")
    # drawn against the approach's limits, which held there, not the lift's
    approach_limits = json.loads(rec.session["approach"])["limits"]
    limit = {p.chart: p.values[0] for p in scene.plots if p.series == "limit"}
    assert limit == {
        "chest": approach_limits["max_chest_n"],
        "armpit": approach_limits["max_armpit_n"],
    }
    assert scene.figure.chest_force.limit_n == approach_limits["max_chest_n"]
    assert ("chest", "planned") not in {(p.chart, p.series) for p in scene.plots}


# -- the go's wait, recorded -----------------------------------------------------------------------


def _recorded(path: Path, end: dict[str, str], state_times_s: Iterator[float]) -> Path:
    """A recording written by liftcli's recorder: states at the given times, and ``end``."""
    from types import SimpleNamespace

    rec = SessionRecorder(path, scene=scene_from_recording)
    rec.begin(
        1_700_000_000_000_000_000,
        {
            "profile_id": "demo",
            "profile_height_mm": "1740",
            "profile_weight_kg": "70",
            "trajectory": json.dumps({"duration_s": 15.0}),
            "go": "asked after the approach",
        },
    )
    for k, t in enumerate(state_times_s):
        st = SimpleNamespace(t_s=t, seq=k, x_m=0.7, y_m=0.98, alpha_rad=0.65, vx_m_s=0.0,
                             vy_m_s=0.0, valpha_rad_s=0.0, chest_n=18.0, armpit_n=1.0,
                             foot_x_n=5.0, foot_y_n=90.0, flags=0)  # fmt: skip
        rec.state(round(t * 1e9), st, True)
        rec.setpoint(round(t * 1e9), st)  # held where it is
    rec.event(round(-0.5e9), "info", "waiting for the operator's go")
    rec.event(round(2e9), "warning", "the operator's go was withdrawn (chest force 70.0 N is "
              "above its limit 60.0 N) after 2.5 s: nothing was lifted; the holder rests at "
              "the chest, disabled")  # fmt: skip
    rec.finish(end)
    return path


def test_states_recorded_during_the_go_wait_are_not_a_lift(tmp_path: Path) -> None:
    """The go's wait is watched and recorded (states, phase "go"); where the end record says
    the session ended at the go, those states are not reviewed as a lift, whatever their
    times, and the go's answer and wait come from the end record and the events."""
    path = _recorded(
        tmp_path / "wait.mcap",
        {"outcome": "go-refused", "reason_code": "go-refused", "ended_in": "go",
         "go": "withdrawn", "reason": "the operator's go was withdrawn", "approach": "null"},
        (k * 0.01 for k in range(-100, 201)),
    )  # fmt: skip
    result = invoke("review", str(path), "--json")
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["phases"][0]["chest_n"] == {"peak": None, "mean": None}
    assert doc["tracking_error"]["x_mm"]["rms"] is None
    assert doc["session"]["ended_in"] == "go" and not doc["session"]["lift_reached"]
    assert doc["session"]["go"] == {"status": "withdrawn", "recorded": "withdrawn", "wait_s": 2.5}
    assert doc["session"]["approach"] is None
    text = invoke("review", str(path)).stdout
    assert "  go: withdrawn after 2.5 s\n" in text and "  approach: not recorded\n" in text
