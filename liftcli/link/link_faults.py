"""The link's own faults, as the emulator injects them between the host and the robot.

``drop``, ``corrupt``, ``delay``, ``reorder``, ``disconnect``, ``silence`` and ``slow-tare``
(the table in :mod:`liftcli.link.emulator`), written ``KIND[:VALUE][@T_S]`` as the robot's
faults are (:mod:`liftcli.robot.faults`, whose kinds the emulator injects too): the parsing of
the ``--fault`` options, and the seeded draws that decide, frame by frame, which fault strikes.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from liftcli.errors import InputError
from liftcli.robot import faults as robot_faults

LINK_FAULT_KINDS = ("drop", "corrupt", "delay", "reorder", "disconnect", "silence", "slow-tare")
EMULATOR_FAULT_KINDS = LINK_FAULT_KINDS + robot_faults.ROBOT_FAULT_KINDS
# How each link kind is written, for help texts (the robot's kinds: robot_faults.FAULT_SYNTAX).
LINK_FAULT_SYNTAX = {
    "drop": "drop[:FRACTION]",
    "corrupt": "corrupt[:FRACTION]",
    "delay": "delay[:SECONDS]",
    "reorder": "reorder[:FRACTION]",
    "disconnect": "disconnect",
    "silence": "silence",
    "slow-tare": "slow-tare[:SECONDS]",
}
DEFAULT_FRACTION = 0.1
DEFAULT_DELAY_S = 0.02
DEFAULT_TARE_DELAY_S = 0.045


@dataclass(frozen=True)
class LinkFault:
    kind: str
    t_s: float = 0.0
    value: float | None = None  # drop/corrupt/reorder: fraction; delay/slow-tare: seconds

    def spec(self) -> str:
        value = "" if self.value is None else f":{self.value:g}"
        at = "" if self.t_s == -math.inf else f"@{self.t_s:g}"
        return f"{self.kind}{value}{at}"

    def active(self, t_s: float | None) -> bool:
        return t_s is not None and t_s >= self.t_s


def emulator_fault_kinds_help() -> str:
    """Every kind the emulator injects, as a help text writes them (``robot emulate --fault``)."""
    link = ", ".join(LINK_FAULT_SYNTAX[kind] for kind in LINK_FAULT_KINDS)
    return f"{link}, {robot_faults.fault_kinds_help(robot_faults.ROBOT_FAULT_KINDS)}"


def parse_emulator_fault(text: str) -> LinkFault | robot_faults.Fault:
    """``drop:0.05@2`` -> LinkFault; the mock's kinds -> its own Fault (its parser, its rules)."""
    m = robot_faults._SYNTAX.match(text.strip())
    kind = m.group("kind") if m else None
    if kind == "io-error":
        raise InputError(
            "fault io-error belongs to the recording: give it to 'session run', not the emulator"
        )
    if kind not in EMULATOR_FAULT_KINDS:
        usage = "use KIND[:VALUE][@T_S], KIND one of " + ", ".join(EMULATOR_FAULT_KINDS)
        if kind is None:
            raise InputError(f"fault {text!r} is not valid: {usage}")
        raise InputError(f"fault kind {kind!r} is not one of: {', '.join(EMULATOR_FAULT_KINDS)}")
    if kind not in LINK_FAULT_KINDS:
        return robot_faults.parse_fault(text)
    assert m is not None
    value_text, t_text = m.group("value"), m.group("t")
    t_s = 0.0
    if t_text is not None:
        # Negative: before the lift (the handshake, TARE and the approach run there).
        t_s = robot_faults._number(t_text, f"fault {text!r}: time")
    if kind in ("disconnect", "silence"):
        if value_text is not None:
            raise InputError(f"fault {text!r}: {kind} takes no value")
        return LinkFault(kind, t_s)
    if t_text is None and kind not in ("disconnect", "silence"):
        # From the start: also before the lift (the handshake, TARE, the approach and
        # ``robot check`` run at negative session time).
        t_s = -math.inf
    if kind in ("delay", "slow-tare"):
        delay = DEFAULT_DELAY_S if kind == "delay" else DEFAULT_TARE_DELAY_S
        if value_text is not None:
            delay = robot_faults._number(value_text, f"fault {text!r}: delay")
        if not 0 <= delay <= 10:
            raise InputError(f"fault {text!r}: delay {delay:g} s is outside 0-10 s")
        return LinkFault(kind, t_s, delay)
    fraction = DEFAULT_FRACTION
    if value_text is not None:
        fraction = robot_faults._number(value_text, f"fault {text!r}: fraction")
    if not 0 <= fraction <= 1:
        raise InputError(f"fault {text!r}: fraction {fraction:g} is outside 0-1")
    return LinkFault(kind, t_s, fraction)


def parse_emulator_faults(
    texts: list[str] | tuple[str, ...],
) -> tuple[tuple[LinkFault, ...], tuple[robot_faults.Fault, ...]]:
    """(link faults, robot faults) from the ``--fault`` options."""
    parsed = [parse_emulator_fault(t) for t in texts]
    return (
        tuple(f for f in parsed if isinstance(f, LinkFault)),
        tuple(f for f in parsed if isinstance(f, robot_faults.Fault)),
    )


class ConnectionFaults:
    """The link faults of one connection, with their own seeded random stream."""

    def __init__(self, faults: tuple[LinkFault, ...], rng: random.Random) -> None:
        self.faults = faults
        self.rng = rng
        # the kinds there are: asked of every frame, each way, a kind with no fault is no draw
        self._kinds = frozenset(f.kind for f in faults)

    def _value(self, kind: str, t_s: float | None) -> float | None:
        if kind not in self._kinds:
            return None
        values = [f.value or 0.0 for f in self.faults if f.kind == kind and f.active(t_s)]
        return max(values) if values else None

    def happens(self, kind: str, t_s: float | None) -> bool:
        fraction = self._value(kind, t_s)
        return fraction is not None and self.rng.random() < fraction

    def delay_s(self, t_s: float | None, kind: str = "delay") -> float:
        return self._value(kind, t_s) or 0.0

    def on(self, kind: str, t_s: float | None) -> bool:
        return kind in self._kinds and any(f.kind == kind and f.active(t_s) for f in self.faults)
