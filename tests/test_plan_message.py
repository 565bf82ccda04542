"""PLAN's key postures (protocol 2.1, ``docs/hardware-link.md`` §4.10 and §11): the codec, what the
host sends a 2.0 and a 2.1 robot, what the emulator does with them, and that they are the
keyframes ``trajectory generate --json`` prints for the same plan."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import struct
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, QUICK_ROBOT_TOML, REPO
from hypothesis import given
from hypothesis import strategies as st
from test_link_protocol import PLAN_2_0, PLAN_2_1
from test_simlink_rig import SimEmulator, emulator_session
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.errors import InputError, ProtocolError
from liftcli.link import protocol as p
from liftcli.link.emulator import (
    KEY_ALPHA_TOLERANCE_RAD,
    KEY_POSITION_TOLERANCE_M,
    KEY_TIME_TOLERANCE_S,
    EndpointFactory,
    RobotEndpoint,
    mock_endpoint_factory,
    plan_from_message,
)
from liftcli.pipeline import plan
from liftcli.robotconfig import load_robot_config
from liftcli.simtime import SimTime

LIFT_S = 15.0
SHORT_LIFT_S = 12.0  # the 2.0 robot's whole session, on the quick robot


@pytest.fixture(scope="module")
def quick_robot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("robot") / "quick.toml"
    path.write_text(QUICK_ROBOT_TOML, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def lift(quick_robot: Path) -> Any:
    return plan("demo", profiles_folder=BUNDLED_PROFILES, robot_config=quick_robot, duration_s=15)


@pytest.fixture(scope="module")
def lowering(quick_robot: Path) -> Any:
    return plan(
        "demo",
        profiles_folder=BUNDLED_PROFILES,
        robot_config=quick_robot,
        duration_s=LIFT_S,
        lower=True,
    )


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _flat(keys: tuple[p.KeyPosture, ...]) -> list[float]:
    return [v for k in keys for v in (k.t_s, k.x_m, k.y_m, k.alpha_rad)]


def _wire(message: p.PlanMsg) -> p.PlanMsg:
    """``message`` as the robot reads it: through the codec, f32 and all."""
    decoded = p.decode(p.encode(1, 0, message)[1:-1]).message
    assert isinstance(decoded, p.PlanMsg)
    return decoded


# -- the codec -------------------------------------------------------------------------------

f32s = st.floats(width=32, allow_nan=False, allow_infinity=False)
keys_or_none = st.none() | st.tuples(*[st.builds(p.KeyPosture, f32s, f32s, f32s, f32s)] * 5)


@given(
    request=st.integers(0, 2**32 - 1),
    direction=st.integers(0, 255),
    sex=st.integers(0, 255),
    person=st.tuples(f32s, f32s, f32s),
    profile=st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E), max_size=24),
    forces=st.tuples(*[st.tuples(f32s, f32s, f32s, f32s)] * 5),
    keys=keys_or_none,
)
@pytest.mark.slow  # over 0.3 s of CPU
def test_a_plan_round_trips_with_or_without_its_key_postures(
    request: int,
    direction: int,
    sex: int,
    person: tuple[float, float, float],
    profile: str,
    forces: tuple[tuple[float, float, float, float], ...],
    keys: tuple[p.KeyPosture, ...] | None,
) -> None:
    height_m, weight_kg, duration_s = person
    msg = p.PlanMsg(request, direction, sex, height_m, weight_kg, duration_s, profile, forces, keys)
    wire = p.encode(7, 9, msg)
    assert len(msg.pack()) == (124 if keys is None else 204)
    assert p.decode(wire[1:-1]) == p.Frame(7, 9, msg)


def _payload(message: p.PlanMsg, tail: bytes = b"", *, cut: int = 0) -> bytes:
    """The frame of ``message`` with ``tail`` appended to (or ``cut`` bytes cut off) its
    payload, its CRC made right again."""
    body = p.cobs_decode(p.encode(3, 0, message)[1:-1])
    payload = body[p.HEADER.size : len(body) - p.CRC.size - cut] + tail
    head = body[: p.HEADER.size] + payload
    return p.cobs_encode(head + p.CRC.pack(p.crc32(head)))


def test_a_2_0_plan_has_no_key_postures_and_a_later_minors_tail_is_ignored() -> None:
    assert _wire(PLAN_2_0).keys is None
    later = p.decode(_payload(PLAN_2_1, b"\x01\x02\x03\x04")).message
    assert isinstance(later, p.PlanMsg) and later.keys == _wire(PLAN_2_1).keys


@pytest.mark.parametrize("cut", [4, 40, 76])
def test_a_plan_between_the_2_0_and_the_2_1_layout_is_malformed(cut: int) -> None:
    with pytest.raises(ProtocolError, match=rf"PLAN payload of {204 - cut} bytes: 2.0's is 124"):
        p.decode(_payload(PLAN_2_1, cut=cut))


@pytest.mark.parametrize("field", ["t_s", "x_m", "y_m", "alpha_rad"])
def test_a_key_posture_that_is_not_a_number_makes_the_frame_malformed(field: str) -> None:
    assert PLAN_2_1.keys is not None
    keys = list(PLAN_2_1.keys)
    keys[3] = dataclasses.replace(keys[3], **{field: math.inf})
    bad = dataclasses.replace(PLAN_2_1, keys=tuple(keys))
    with pytest.raises(ProtocolError, match=f"PLAN: key posture 3 {field} is not a finite"):
        p.decode(p.encode(1, 0, bad)[1:-1])


def test_a_plan_packs_five_key_postures_or_none() -> None:
    assert PLAN_2_1.keys is not None
    with pytest.raises(ProtocolError, match="4 key postures, not 5"):
        dataclasses.replace(PLAN_2_1, keys=PLAN_2_1.keys[:4]).pack()


# -- what the host sends -----------------------------------------------------------------------


@pytest.mark.parametrize("which", ["lift", "lowering"])
def test_plan_carries_the_trajectorys_knots_the_start_pose_first(
    which: str, lift: Any, lowering: Any
) -> None:
    chosen = lift if which == "lift" else lowering
    keys = _wire(p.plan_message(chosen)).keys
    assert keys is not None
    traj = chosen.trajectory
    assert [k.t_s for k in keys] == pytest.approx(list(traj.knot_times_s), abs=1e-6)
    expected_times = [0.0, 5.0, 10.0, 18.0, 26.0]
    if which == "lowering":
        expected_times = [26.0 - t for t in reversed(expected_times)]
    assert [k.t_s for k in keys] == pytest.approx([t * LIFT_S / 26.0 for t in expected_times])
    start = traj.evaluate(0.0)[0]  # where the lift begins: the leaning-on phase's pose
    assert (keys[0].x_m, keys[0].y_m, keys[0].alpha_rad) == pytest.approx(tuple(start), abs=1e-6)
    end = traj.evaluate(traj.duration_s)[0]
    assert (keys[-1].x_m, keys[-1].y_m, keys[-1].alpha_rad) == pytest.approx(tuple(end), abs=1e-6)
    if which == "lowering":  # the lowering begins where the lift ends, at the saddle's C5
        assert (keys[0].x_m, keys[0].y_m) == pytest.approx(
            tuple(lift.trajectory.evaluate(LIFT_S)[0][:2]), abs=1e-6
        )


def test_a_2_0_robot_is_sent_the_2_0_plan_and_a_2_1_robot_the_key_postures(lift: Any) -> None:
    assert p.plan_message(lift, robot_minor=0).keys is None
    assert len(p.plan_message(lift, robot_minor=0).pack()) == 124
    assert dataclasses.replace(p.plan_message(lift, robot_minor=1), keys=None) == (
        p.plan_message(lift, robot_minor=0)
    )
    for minor in (1, 2, 255):  # a later minor knows 2.1's tail
        assert p.plan_message(lift, robot_minor=minor).keys == p.key_postures(lift.trajectory)
    assert p.plan_message(lift).keys is not None  # by default, this version's PLAN


@pytest.mark.parametrize("lower", [False, True], ids=["lift", "lowering"])
def test_trajectory_generate_json_lists_the_key_postures_plan_carries(
    lower: bool, quick_robot: Path
) -> None:
    args = ["trajectory", "generate", "demo", "--json", "--profiles-dir", str(BUNDLED_PROFILES)]
    args += ["--robot-config", str(quick_robot), "--duration", f"{LIFT_S:g}"]
    result = CliRunner().invoke(app, args + (["--lower"] if lower else []))
    assert result.exit_code == 0, result.stderr
    keyframes = json.loads(result.stdout)["keyframes"]
    same = plan(
        "demo",
        profiles_folder=BUNDLED_PROFILES,
        robot_config=quick_robot,
        duration_s=LIFT_S,
        lower=lower,
    )
    keys = _wire(p.plan_message(same)).keys
    assert keys is not None
    printed = [(k["t_s"], k["x_m"], k["y_m"], math.radians(k["alpha_deg"])) for k in keyframes]
    carried = [(k.t_s, k.x_m, k.y_m, k.alpha_rad) for k in keys]
    assert carried == [tuple(_f32(v) for v in row) for row in printed]


# -- what the emulator does with them --------------------------------------------------------


class _Host:
    """Frames straight to an endpoint, as a host sends them, before any lift."""

    def __init__(self, endpoint: RobotEndpoint) -> None:
        self.endpoint, self.seq = endpoint, 0
        self.send(p.Hello(rate_hz=100, nonce=1))

    def send(self, message: p.Message) -> p.Message:
        self.seq += 1
        if isinstance(message, p.PlanMsg):
            message = _wire(dataclasses.replace(message, request=self.seq))
        answer = self.endpoint.on_frame(p.Frame(self.seq, self.seq * 10_000, message))
        assert answer is not None
        return answer[0]

    def plan(self, message: p.PlanMsg) -> p.Ack:
        answer = self.send(message)
        assert isinstance(answer, p.State)
        return p.Ack(answer.ack_result)


def _moved(message: p.PlanMsg, index: int, **by: float) -> p.PlanMsg:
    """``message`` with key posture ``index`` moved ``by`` (field: amount)."""
    assert message.keys is not None
    keys = list(message.keys)
    old = keys[index]
    keys[index] = dataclasses.replace(old, **{f: getattr(old, f) + d for f, d in by.items()})
    return dataclasses.replace(message, keys=tuple(keys))


def test_the_emulator_simulates_a_plan_whose_key_postures_are_its_own(
    lift: Any, lowering: Any
) -> None:
    make = mock_endpoint_factory(None, robot_config=lift.robot)
    host = _Host(make())
    for chosen in (lift, lowering):
        assert host.plan(p.plan_message(chosen)) == p.Ack.OK
        simulated = make.machine.robot.person.trajectory  # type: ignore[union-attr]
        assert simulated.direction == chosen.trajectory.direction
        assert _flat(p.key_postures(simulated)) == pytest.approx(
            _flat(p.key_postures(chosen.trajectory)), abs=1e-6
        )
    assert host.plan(p.plan_message(lift, robot_minor=0)) == p.Ack.OK  # a 2.0 host's plan


# Just within and just beyond each tolerance (docs/hardware-link.md §4.10).
WITHIN = {
    "time": {"t_s": 0.9 * KEY_TIME_TOLERANCE_S},
    "x": {"x_m": 0.9 * KEY_POSITION_TOLERANCE_M},
    "y": {"y_m": -0.9 * KEY_POSITION_TOLERANCE_M},
    "alpha": {"alpha_rad": 0.9 * KEY_ALPHA_TOLERANCE_RAD},
}
BEYOND = {
    "time": ({"t_s": 2 * KEY_TIME_TOLERANCE_S}, "time (s)"),
    "x": ({"x_m": 1.5 * KEY_POSITION_TOLERANCE_M}, "x (mm)"),
    "y": ({"y_m": -1.5 * KEY_POSITION_TOLERANCE_M}, "y (mm)"),
    "alpha": ({"alpha_rad": 1.5 * KEY_ALPHA_TOLERANCE_RAD}, "alpha (deg)"),
}


@pytest.mark.parametrize("axis", list(WITHIN))
def test_key_postures_within_the_tolerance_are_simulated(axis: str, lift: Any) -> None:
    make = mock_endpoint_factory(None, robot_config=lift.robot)
    host = _Host(make())
    assert host.plan(_moved(p.plan_message(lift), 2, **WITHIN[axis])) == p.Ack.OK
    assert make.machine.plan is not None


@pytest.mark.parametrize("axis", list(BEYOND))
@pytest.mark.parametrize("index", [0, 4])
def test_key_postures_beyond_the_tolerance_are_answered_invalid_and_logged(
    axis: str, index: int, lift: Any
) -> None:
    make = mock_endpoint_factory(None, robot_config=lift.robot)
    endpoint = make()
    host = _Host(endpoint)
    before = make.machine.robot
    change, what = BEYOND[axis]
    assert host.plan(_moved(p.plan_message(lift), index, **change)) == p.Ack.INVALID
    assert make.machine.plan is None and make.machine.robot is before  # nothing kept
    assert endpoint.note is not None
    assert endpoint.note.startswith(f"PLAN refused (invalid): PLAN: key posture {index} (at ")
    assert f"off in {what} from the lift the simulated robot plans" in endpoint.note


def test_a_lifts_key_postures_sent_as_a_lowering_are_answered_invalid(
    lift: Any, lowering: Any
) -> None:
    """The direction and the key postures disagree: the host would command the lift while
    the emulator simulates the lowering."""
    wrong = dataclasses.replace(p.plan_message(lowering), keys=p.key_postures(lift.trajectory))
    host = _Host(mock_endpoint_factory(None, robot_config=lift.robot)())
    assert host.plan(wrong) == p.Ack.INVALID


def test_the_documents_plan_vector_is_one_the_emulator_accepts() -> None:
    """§10's 2.1 PLAN carries its person's own knots (to 0.1 mm), on the default robot."""
    traj = plan_from_message(_wire(PLAN_2_1), load_robot_config(None))
    assert traj.duration_s == 26.0
    assert PLAN_2_1.keys is not None
    with pytest.raises(InputError, match=r"key posture 1 .* off in y"):
        plan_from_message(_wire(_moved(PLAN_2_1, 1, y_m=0.01)), load_robot_config(None))


# -- a 2.0 robot and this host -------------------------------------------------------------------


class _Robot20(RobotEndpoint):
    """A robot built to protocol 2.0, strictly: its HELLO_ACK gives minor 0, and a PLAN longer
    than the 124 bytes it knows it counts as corrupt (it answers nothing), as a firmware that
    checks a payload's length exactly would. ``plans`` records each PLAN it took."""

    plans: list[p.PlanMsg]

    def on_frame(self, frame: p.Frame) -> tuple[p.Message, int] | None:
        msg = frame.message
        if isinstance(msg, p.PlanMsg):
            if msg.keys is not None:
                self.rx_corrupt += 1
                return None
            self.plans.append(msg)
        answer = super().on_frame(frame)
        if answer is not None and isinstance(answer[0], p.HelloAck):
            return dataclasses.replace(answer[0], minor=0), answer[1]
        return answer


def _robots_20(make: EndpointFactory, plans: list[p.PlanMsg]) -> Any:
    def endpoint(**clocks: Any) -> RobotEndpoint:
        robot = _Robot20(
            make._make_robot,
            make.robot_config,
            machine=make.machine,
            tare_max_load_n=make.tare_max_load_n,
            needs_plan=make.needs_plan,
            **clocks,
        )
        robot.plans = plans
        return robot

    return endpoint


def test_the_host_sends_a_2_0_robot_the_2_0_plan(lift: Any) -> None:
    plans: list[p.PlanMsg] = []
    emu = SimEmulator(_robots_20(mock_endpoint_factory(None, robot_config=lift.robot), plans))
    robot = emu.robot(SimTime(), plan=lift)
    try:
        robot.connect()
        assert robot.hello_ack is not None and robot.hello_ack.minor == 0
    finally:
        robot.close()
    [sent] = plans
    assert sent == _wire(p.plan_message(lift, robot_minor=0, request=sent.request))


def test_the_strict_2_0_robot_does_refuse_a_2_1_plan(lift: Any) -> None:
    """The double is strict: a host that sent it 2.1's PLAN would get no answer."""
    plans: list[p.PlanMsg] = []
    endpoint = _robots_20(mock_endpoint_factory(None, robot_config=lift.robot), plans)()
    host = _Host(endpoint)
    assert endpoint.on_frame(p.Frame(9, 90_000, _wire(p.plan_message(lift)))) is None
    assert host.plan(p.plan_message(lift, robot_minor=0)) == p.Ack.OK
    assert len(plans) == 1 and endpoint.rx_corrupt == 1


@pytest.mark.slow  # a whole session (the approach, leaning on and a 12 s lift), simulated
def test_a_2_0_robot_gets_a_whole_lift_through(
    quick_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An emulator with no person of its own moves nobody without a PLAN: the lift completes
    only on the 2.0 PLAN the host sent it, simulated as a 2.0 robot would."""
    plans: list[p.PlanMsg] = []
    make = mock_endpoint_factory(None, robot_config=load_robot_config(quick_robot))
    emu = SimEmulator(_robots_20(make, plans)).install(monkeypatch)  # one robot: make.machine
    out = tmp_path / "lift.mcap"
    result = emulator_session(
        "demo",
        "--profiles-dir", str(BUNDLED_PROFILES),
        "--robot-config", str(quick_robot),
        "--duration", f"{SHORT_LIFT_S:g}",
        "--out", str(out),
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    [sent] = plans
    assert sent.keys is None and sent.duration_s == SHORT_LIFT_S
    assert make.machine.received["SETPOINT"] > 1000  # the lift went to this robot
    assert all(link.endpoint.rx_corrupt == 0 for link in emu.links)


# -- the version, where it is named ----------------------------------------------------------


def test_the_readme_and_the_document_name_the_protocols_version() -> None:
    version = f"{p.PROTOCOL_MAJOR}.{p.PROTOCOL_MINOR}"
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    doc = (REPO / "docs" / "hardware-link.md").read_text(encoding="utf-8")
    assert re.findall(r"the wire protocol \(version ([\d.]+)\)", readme) == [version]
    assert doc.splitlines()[0].endswith(f"liftcli's wire protocol, version {version}")
    assert f"This is version **{version}**." in doc
    assert re.search(rf"^\| {re.escape(version)} \| ", doc, re.M)  # its row in §11's table
