"""Every answer code of every message gets the host reaction ``docs/hardware-link.md`` §4.6 gives
it (issue 21, point 4): the table is read from the document, and each of its cells is walked
against the host (:class:`~liftcli.link.client.LinkRobot`), over the simulated serial line in
simulated time, against the emulator's honest robot whose answer to that one message is
rewritten to that one code (``tests/test_simlink_rig.py``'s hostile endpoints).

What each reaction looks like from the host's caller:

* used, checked, ignored: the call returns and the link stays sound (used and ignored cannot be
  told apart from outside: both take the STATE; "checked" is then bitten separately, by an OK
  whose STATE does not show what was asked);
* refused: one LinkError naming the message and the code; the link stays sound;
* link fails: one LinkError naming the message and the code, and the link's health says so;
* stop: :class:`~liftcli.link.client.SetpointRefused` naming the code (a protective stop).

No cell is impossible to provoke with a rewriting robot; the ones a robot built to §4.9 never
gives (a HEARTBEAT or STOP answered with anything but OK, NO_SESSION after the handshake,
UNSUPPORTED for a 2.x message, an unknown code) are exactly the "link fails" cells.

Then the HEARTBEAT cells end to end (the clean-room robot's finding: answered NOT_ENABLED,
FAULT_LATCHED, NOT_ALLOWED or INVALID, the host went on and lifted): ``session run`` is refused
before motion (exit 2) and stopped in the approach and the lift (exit 3).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, NEAR_ROBOT_TOML
from hostile_robot import type_of
from test_simlink_rig import HostileEndpoints, SimEmulator
from typer.testing import CliRunner, Result

from liftcli.cli.app import app
from liftcli.errors import LinkError
from liftcli.link import protocol as p
from liftcli.link.client import LinkRobot, Reaction, SetpointRefused, host_reaction
from liftcli.pipeline import plan
from liftcli.robot.interface import Setpoint
from liftcli.simtime import SimTime

DOC = Path(__file__).resolve().parents[1] / "docs" / "hardware-link.md"
T = p.MsgType
A = p.Ack
UNKNOWN_CODE = 77  # the table's "unknown code" column
LIFT_S = 15.0


def _code_of(header: str) -> int:
    return UNKNOWN_CODE if header == "unknown code" else int(A[header])


def _reaction_of(cell: str) -> Reaction:
    word = cell.replace("*", "").strip()
    for reaction in Reaction:
        if word.startswith(reaction.value):
            return reaction
    raise AssertionError(f"§4.6: a cell that names no reaction: {cell!r}")


def document_table() -> dict[tuple[str, int], Reaction]:
    """§4.6's "host's reaction to every answer code" table: (message, code) -> reaction."""
    lines = DOC.read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| answered | OK |"))
    codes = [_code_of(h.strip()) for h in lines[start].strip("|").split("|")[1:]]
    table: dict[tuple[str, int], Reaction] = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        # a cell's parenthesis may hold a quoted message, never a "|"
        message, *cells = (c.strip() for c in line.strip().strip("|").split("|"))
        assert len(cells) == len(codes), line
        for code, cell in zip(codes, cells, strict=True):
            table[message, code] = _reaction_of(cell)
    return table


TABLE = document_table()
MESSAGES = ("HEARTBEAT", "SETPOINT", "ENABLE", "DISABLE", "TARE", "PLAN", "STOP")
CODES = (*(int(a) for a in A), UNKNOWN_CODE)


def test_the_document_has_a_cell_for_every_message_and_code() -> None:
    assert sorted(TABLE) == sorted((m, c) for m in MESSAGES for c in CODES)


def test_the_hosts_table_is_the_documents() -> None:
    differ = {cell: (want, host_reaction(*cell)) for cell, want in TABLE.items()}
    assert {k: v for k, v in differ.items() if v[0] is not v[1]} == {}


# -- every cell against the host ------------------------------------------------------------------


@pytest.fixture(scope="module")
def demo() -> Any:
    return plan("demo", profiles_folder=BUNDLED_PROFILES, duration_s=LIFT_S)


class Answer:
    """The robot's answer to ``kind`` frames rewritten to ``code`` once :attr:`armed`, with
    ``changes`` more (``flags=``, ``mode=``): the rest of the conversation is honest."""

    def __init__(self, kind: T, code: int, **changes: Any) -> None:
        self.kind, self.code, self.changes = int(kind), code, changes
        self.armed = False

    def __call__(self, request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        if self.armed and isinstance(answer, p.State) and type_of(request.message) == self.kind:
            import dataclasses

            return dataclasses.replace(answer, ack_result=self.code, **self.changes)
        return answer


def _host(demo: Any, answer: Answer, *, with_plan: bool = False) -> LinkRobot:
    emu = SimEmulator(HostileEndpoints(demo, answer))
    return emu.robot(SimTime(), plan=demo if with_plan else None)


def _hold_pose(robot: LinkRobot) -> None:
    """One cycle of setpoints: the pose the robot reports, held."""
    s = robot.read_state()
    robot.command(Setpoint(s.t_s, s.x_m, s.y_m, s.alpha_rad, 0.0, 0.0, 0.0))
    robot.read_state()


def _enabled(robot: LinkRobot) -> None:
    robot.connect()
    robot.tare()
    robot.enable()
    _hold_pose(robot)


# For each message: (what brings the host to where it sends it, the call that sends it and
# takes the answer). The rewrite is armed in between.
Step = Callable[[LinkRobot], None]
SCENES: dict[str, tuple[Step, Step]] = {
    "HEARTBEAT": (_enabled, lambda r: r.read_state()),  # and at connect(): below
    "SETPOINT": (_enabled, _hold_pose),
    "ENABLE": (lambda r: (r.connect(), r.tare()), lambda r: r.enable()),
    "DISABLE": (_enabled, lambda r: (r.disable(), r.read_state())),
    "TARE": (lambda r: r.connect(), lambda r: r.tare()),
    "PLAN": (lambda r: None, lambda r: r.connect()),  # PLAN goes at connect()
    "STOP": (_enabled, lambda r: (r.protective_stop(), r.read_state(), r.read_state())),
}
TYPES = {"HEARTBEAT": T.HEARTBEAT, "SETPOINT": T.SETPOINT, "ENABLE": T.ENABLE}
TYPES |= {"DISABLE": T.DISABLE, "TARE": T.TARE, "PLAN": T.PLAN, "STOP": T.STOP}


def _observe(robot: LinkRobot, call: Step) -> tuple[str, str]:
    """What the host did: ("carried on" | "refused" | "link fails" | "stop", its message)."""
    try:
        call(robot)
    except SetpointRefused as exc:
        return "stop", str(exc)
    except LinkError as exc:
        return ("link fails" if robot.health() is not None else "refused"), str(exc)
    if robot.health() is not None:
        return "link fails", str(robot.health())
    return "carried on", ""


def _expected(reaction: Reaction) -> str:
    if reaction in (Reaction.USED, Reaction.CHECKED, Reaction.IGNORED):
        return "carried on"
    return reaction.value


def _code_words(code: int) -> str:
    if code == UNKNOWN_CODE:
        return f"an unknown code {code}"
    return A(code).name.lower().replace("_", "-")


def _cell_id(cell: tuple[str, int]) -> str:
    return f"{cell[0]}-{'unknown' if cell[1] == UNKNOWN_CODE else A(cell[1]).name}"


def _check_words(message: str, code: int, seen: str, text: str) -> None:
    """A refusal or failure names the message and what the robot answered; never "stopped
    answering" for a robot that answered."""
    if seen == "carried on":
        return
    assert "stopped answering" not in text, text
    assert _code_words(code) in text, (code, text)
    if seen == "refused":
        assert f"the robot refused {message}" in text, text
    elif seen == "link fails":
        assert f"the robot answered {message} with {_code_words(code)}" in text, text
    else:
        assert "the robot refused SETPOINT" in text, text


@pytest.mark.parametrize("cell", sorted(TABLE), ids=_cell_id)
def test_every_cell_of_the_table_is_the_hosts_reaction(demo: Any, cell: tuple[str, int]) -> None:
    message, code = cell
    answer = Answer(TYPES[message], code)
    robot = _host(demo, answer, with_plan=message == "PLAN")
    prepare, call = SCENES[message]
    try:
        prepare(robot)
        answer.armed = True
        seen, text = _observe(robot, call)
    finally:
        robot.close()
    assert seen == _expected(TABLE[cell]), (cell, TABLE[cell], text)
    _check_words(message, code, seen, text)


@pytest.mark.parametrize("code", CODES, ids=lambda c: _cell_id(("HEARTBEAT", c)))
def test_every_heartbeat_cell_holds_in_the_pre_flight_too(demo: Any, code: int) -> None:
    """The first HEARTBEAT, at connect(): the session's first state, before anything moves."""
    answer = Answer(T.HEARTBEAT, code)
    answer.armed = True
    robot = _host(demo, answer)
    try:
        seen, text = _observe(robot, lambda r: r.connect())
    finally:
        robot.close()
    assert seen == _expected(TABLE["HEARTBEAT", code]), (code, text)
    _check_words("HEARTBEAT", code, seen, text)


@pytest.mark.parametrize(
    ("message", "changes", "fragment"),
    [
        pytest.param(
            "ENABLE",
            {"mode": p.Mode.DISABLED},
            "the robot acknowledged ENABLE but reports mode disabled",
            id="enable-not-enabled",
        ),
        pytest.param(
            "ENABLE",
            {"mode": p.Mode.STOPPED, "fault": p.Fault.AXIS_FAULT},
            "the robot acknowledged ENABLE but reports mode stopped, fault axis-fault",
            id="enable-faulted",
        ),
        pytest.param(
            "TARE",
            {"flags": p.StateFlag(0)},
            "the robot answered TARE OK, but the force sensors are not tared",
            id="tare-untared",
        ),
    ],
)
def test_a_checked_ok_is_refused_when_its_state_does_not_show_it(
    demo: Any, message: str, changes: dict[str, Any], fragment: str
) -> None:
    answer = Answer(TYPES[message], A.OK, **changes)
    robot = _host(demo, answer)
    prepare, call = SCENES[message]
    try:
        prepare(robot)
        answer.armed = True
        seen, text = _observe(robot, call)
    finally:
        robot.close()
    assert (seen, fragment in text) == ("refused", True), text


# -- the HEARTBEAT cells end to end: refused before motion, stopped once it moves ---------------

REFUSALS = (A.NOT_ENABLED, A.FAULT_LATCHED, A.NOT_ALLOWED, A.INVALID)


@pytest.fixture(scope="module")
def near_robot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("robot") / "near.toml"
    path.write_text(NEAR_ROBOT_TOML, encoding="utf-8")
    return path


class HeartbeatAnswer:
    """HEARTBEAT answered ``code`` from ``when`` on: "pre-flight" (the first), "approach" (once
    a SETPOINT came), or a session time (a HEARTBEAT carries it)."""

    def __init__(self, code: int, when: str | float) -> None:
        self.code, self.when = code, when
        self.moving = False

    def __call__(self, request: p.Frame, answer: p.Message) -> p.Message | bytes | None:
        msg = request.message
        self.moving = self.moving or isinstance(msg, p.Setpoint)
        if not isinstance(msg, p.Heartbeat) or not isinstance(answer, p.State):
            return answer
        if self.when == "approach":
            on = self.moving
        elif isinstance(self.when, float):
            on = msg.session_t_us * 1e-6 >= self.when
        else:
            on = True
        if not on:
            return answer
        import dataclasses

        return dataclasses.replace(answer, ack_result=self.code)


def _session(
    lift: Any, rewrite: Any, out: Path, monkeypatch: pytest.MonkeyPatch, robot_config: Path
) -> tuple[Result, HostileEndpoints]:
    robot = HostileEndpoints(lift, rewrite)
    SimEmulator(robot).install(monkeypatch)
    args = [
        "session", "run", "demo", "--robot", "emulator", "--speed", "max",
        "--profiles-dir", str(BUNDLED_PROFILES), "--duration", f"{LIFT_S:g}",
        "--robot-config", str(robot_config), "--out", str(out), "--quiet", "--yes",
    ]  # fmt: skip
    return CliRunner().invoke(app, args), robot


def _one_line(result: Result, code: int, *fragments: str) -> str:
    assert result.exit_code == code, (result.exit_code, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("liftcli: error: "), result.stderr
    assert "Traceback" not in result.stdout + result.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def near(near_robot: Path) -> Any:
    return plan(
        "demo", profiles_folder=BUNDLED_PROFILES, robot_config=near_robot, duration_s=LIFT_S
    )


@pytest.mark.parametrize("code", REFUSALS, ids=lambda c: c.name)
def test_a_heartbeat_refusal_in_the_pre_flight_refuses_the_session(
    near: Any, near_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: A
) -> None:
    rewrite = HeartbeatAnswer(code, "pre-flight")
    result, robot = _session(near, rewrite, tmp_path / "x.mcap", monkeypatch, near_robot)
    name = _code_words(code)
    _one_line(result, 2, f"the robot answered HEARTBEAT with {name}")
    assert not robot.got(T.ENABLE) and not robot.got(T.SETPOINT)  # nothing moved


@pytest.mark.parametrize("code", REFUSALS, ids=lambda c: c.name)
def test_a_heartbeat_refusal_in_the_approach_is_a_protective_stop(
    near: Any, near_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: A
) -> None:
    out = tmp_path / "x.mcap"
    rewrite = HeartbeatAnswer(code, "approach")
    result, robot = _session(near, rewrite, out, monkeypatch, near_robot)
    name = _code_words(code)
    line = _one_line(result, 3, "during the approach", f"the robot answered HEARTBEAT with {name}")
    assert "stopped answering" not in line  # it answered: "the robot broke the protocol"
    assert robot.got(T.STOP)
    from liftcli.recording.reader import read_info

    end = read_info(out).end
    assert end["reason_code"] == "robot-error", end
    assert re.search(f"broke the protocol: .*HEARTBEAT with {name}", end["reason"]), end


@pytest.mark.slow  # the approach and half a second of the lift, over the simulated line
@pytest.mark.parametrize("code", REFUSALS, ids=lambda c: c.name)
def test_a_heartbeat_refusal_in_the_lift_is_a_protective_stop(
    near: Any, near_robot: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: A
) -> None:
    rewrite = HeartbeatAnswer(code, 0.5)
    result, robot = _session(near, rewrite, tmp_path / "x.mcap", monkeypatch, near_robot)
    name = _code_words(code)
    _one_line(result, 3, "protective stop at t = 0.5", f"the robot answered HEARTBEAT with {name}")
    assert robot.got(T.SETPOINT) and robot.got(T.STOP)
