"""Injected faults (``--fault KIND[:VALUE][@T_S]``): every kind in the help texts, and times
before the lift (negative session time: the approach) on the mock and the emulator."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import BUNDLED_PROFILES

from liftcli.errors import InputError
from liftcli.link.emulator import (
    EMULATOR_FAULT_KINDS,
    LINK_FAULT_KINDS,
    LINK_FAULT_SYNTAX,
    LinkFault,
    emulator_fault_kinds_help,
    parse_emulator_fault,
)
from liftcli.robot.faults import FAULT_KINDS, FAULT_SYNTAX, fault_kinds_help, parse_fault


def test_the_help_texts_write_every_kind() -> None:
    assert set(FAULT_SYNTAX) == set(FAULT_KINDS)
    assert set(LINK_FAULT_SYNTAX) == set(LINK_FAULT_KINDS)
    listed = fault_kinds_help().split(", ")
    assert [s.split("[")[0] for s in listed] == list(FAULT_KINDS)
    assert "no-contact" in listed and "early-contact[:MM]" in listed
    emulated = emulator_fault_kinds_help().split(", ")
    assert [s.split("[")[0] for s in emulated] == list(EMULATOR_FAULT_KINDS)
    from liftcli.cli.robot import EMULATOR_FAULT_KINDS_HELP

    assert emulator_fault_kinds_help() == EMULATOR_FAULT_KINDS_HELP


def test_session_run_help_lists_every_fault_kind() -> None:
    from typer.testing import CliRunner

    from liftcli.cli.app import app

    result = CliRunner().invoke(app, ["session", "run", "--help"], env={"COLUMNS": "300"})
    flat = "".join(result.stdout.replace("│", " ").split())  # wrapped at any hyphen
    for kind in FAULT_KINDS:
        assert kind in flat, kind
    result = CliRunner().invoke(app, ["robot", "emulate", "--help"], env={"COLUMNS": "300"})
    flat = "".join(result.stdout.replace("│", " ").split())  # wrapped at any hyphen
    for kind in EMULATOR_FAULT_KINDS:
        assert kind in flat, kind


@pytest.mark.parametrize(
    "text", ["chest-spike:30@-3", "sensor-freeze@-0.5", "axis-fault:x@-12", "chest-spike@-600"]
)
def test_a_robot_fault_may_come_before_the_lift(text: str) -> None:
    t_s = float(text.split("@")[1])
    assert parse_fault(text).t_s == t_s
    emulated = parse_emulator_fault(text)
    assert not isinstance(emulated, LinkFault) and emulated.t_s == t_s
    assert parse_fault(parse_fault(text).spec()) == parse_fault(text)  # recorded, read back


@pytest.mark.parametrize("text", ["disconnect@-3", "silence@-1.5", "drop:0.2@-4", "slow-tare@-9"])
def test_a_link_fault_may_come_before_the_lift(text: str) -> None:
    fault = parse_emulator_fault(text)
    assert isinstance(fault, LinkFault) and fault.t_s == float(text.split("@")[1])
    assert not fault.active(fault.t_s - 0.01) and fault.active(fault.t_s)


def test_the_recordings_fault_comes_in_the_lift_only() -> None:
    # The session injects io-error from its lift's loop: before t = 0 it would only wait.
    with pytest.raises(InputError, match="must not be negative"):
        parse_fault("io-error@-1")


@pytest.mark.slow
def test_a_chest_spike_in_the_approach_trips_its_force_limit(tmp_path: Path) -> None:
    from liftcli.session.request import SessionRequest
    from liftcli.session.runner import run_session
    from liftcli.session.vocabulary import Outcome, TripCode

    req = SessionRequest(
        "demo",
        profiles_folder=BUNDLED_PROFILES,
        duration_s=15.0,
        speed="max",
        faults=("chest-spike:100@-10",),  # in the approach, before leaning on
        out=tmp_path / "spike.mcap",
    )
    result = run_session(req)
    assert result.outcome == Outcome.PROTECTIVE_STOP
    assert result.reason_code == TripCode.APPROACH_FORCE, result.reason
    assert result.stopped_at_s == pytest.approx(-10.0, abs=0.015)
    # The approach's peak is the force it stopped on (115.2 N), not the last one it moved on
    # (18.5 N): review said "peak chest force 18.5 N" under a stop at 115.2 N.
    tripped_n = float(result.reason.split("chest force ")[1].split(" N")[0])
    assert result.approach is not None
    assert round(result.approach.peak_chest_n, 1) == tripped_n
