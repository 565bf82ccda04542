"""What the robot's answers mean to the host: the reaction to every answer code of every
message (``docs/hardware-link.md`` §4.6's table, :func:`host_reaction`), the ways the link
fails (:class:`FailureKind`, :class:`LinkFailed`) and the words for each.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from liftcli.errors import LiftError, LinkError
from liftcli.link import protocol as p


class FailureKind(StrEnum):
    CONNECTION_LOST = "connection-lost"  # the port itself failed: nothing more is sent
    REFUSED = "refused"  # a SETPOINT answered with a refusal code
    NONSENSE = "nonsense"  # an answer code no sound robot gives once the session runs
    SILENT = "silent"  # no valid state within the watchdog
    BUDGET = "budget"  # more frames lost or corrupt than the link's budget


@dataclass(frozen=True)
class LinkFailure:
    """Why the link failed, once: what it is (``kind``) and the words for it (``text``)."""

    kind: FailureKind
    text: str

    def __str__(self) -> str:
        return self.text


class LinkFailed(LinkError):
    """The link failed (:meth:`LinkRobot.health`): ``kind`` says how, so that a stop's reason
    says what the robot did (went quiet, or answered what no sound robot answers)."""

    def __init__(self, message: str, kind: FailureKind) -> None:
        super().__init__(message)
        self.kind = kind


class SetpointRefused(LinkFailed):
    """The robot answered a SETPOINT with a refusal (NOT_ENABLED, FAULT_LATCHED, ...): the
    lift is not being carried out; a protective stop follows. ``code`` is the answer code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message, FailureKind.REFUSED)
        self.code = code

    @property
    def code_name(self) -> str:
        """The answer code as the protocol names it (``not-enabled``, ``fault-latched``, ...)."""
        return ack_name(self.code)


def robot_error_reason(exc: LiftError) -> str:
    """A robot's error once the holder moves, as its protective stop's reason: what the robot
    did (it went quiet, answered what no sound robot answers, or its line lost frames), so
    that a robot that answered is never said to have stopped answering."""
    kind = exc.kind if isinstance(exc, LinkFailed) else None
    if kind is FailureKind.NONSENSE:
        return f"the robot broke the protocol: {exc}"
    if kind is FailureKind.BUDGET:
        return f"the link to the robot loses too many frames: {exc}"
    return f"the robot stopped answering: {exc}"


def fault_name(code: int) -> str:
    """A fault code as §4.6's fault table names it (``axis-fault``, ``emergency-stop``); one
    not in the table by its number (``code 9``: "the robot reports fault code 9")."""
    try:
        return p.Fault(code).name.lower().replace("_", "-")
    except ValueError:
        return f"code {code}"


def ack_name(code: int) -> str:
    """An answer code as the protocol names it (``not-allowed``), or by its number."""
    try:
        return p.Ack(code).name.lower().replace("_", "-")
    except ValueError:
        return f"code {code}"


ACK_CODES = frozenset(int(a) for a in p.Ack)


class Reaction(StrEnum):
    """What the host does with an answer code, by the message it answers (§4.6's table)."""

    USED = "used"  # carried out: the state is taken
    CHECKED = "checked"  # carried out: the state must show it (ENABLE: enabled; TARE: TARED)
    REFUSED = "refused"  # the command was not carried out: the session is refused before motion
    STOP = "stop"  # a SETPOINT not carried out: the link fails at once, a protective stop
    LINK_FAILS = "link fails"  # an answer no sound robot gives to that frame
    IGNORED = "ignored"  # DISABLE: its STATE's mode is what the host judges next


# The refusal codes: a command the robot's state machine did not carry out (§4.9).
_REFUSALS = (p.Ack.NOT_ENABLED, p.Ack.FAULT_LATCHED, p.Ack.NOT_ALLOWED, p.Ack.INVALID)
# §4.6, "The host's reaction to every answer code": message -> (OK's reaction, a refusal's);
# NO_SESSION, UNSUPPORTED and a code not in the table fail the link for every message but
# DISABLE, whose every answer but OK is ignored.
_REACTIONS: dict[str, tuple[Reaction, Reaction]] = {
    "HEARTBEAT": (Reaction.USED, Reaction.LINK_FAILS),
    "SETPOINT": (Reaction.USED, Reaction.STOP),
    "ENABLE": (Reaction.CHECKED, Reaction.REFUSED),
    "DISABLE": (Reaction.USED, Reaction.IGNORED),
    "TARE": (Reaction.CHECKED, Reaction.REFUSED),
    "PLAN": (Reaction.USED, Reaction.REFUSED),
    "STOP": (Reaction.USED, Reaction.LINK_FAILS),
}
# Why a refusal code to these is nonsense: the state table (§4.9) answers them OK in every mode.
_ALWAYS_OK = frozenset({"HEARTBEAT", "STOP"})


def host_reaction(message: str, code: int) -> Reaction:
    """The host's reaction to answer ``code`` to a frame of type ``message`` (its name, as
    ``MsgType`` spells it), as §4.6's table gives it. A message the host does not send (or
    whose name it has forgotten) fails the link on every code no robot gives any host frame."""
    ok, refusal = _REACTIONS.get(message, (Reaction.USED, Reaction.IGNORED))
    if code == p.Ack.OK:
        return ok
    if code in _REFUSALS:
        return refusal
    return Reaction.IGNORED if message == "DISABLE" else Reaction.LINK_FAILS


def nonsense(answered: str, code: int) -> str:
    """An answer no sound robot gives to that frame, named with what it answered."""
    if code not in ACK_CODES:
        return f"the robot answered {answered} with an unknown code {code}"
    if code == p.Ack.NO_SESSION:
        why = " (the robot lost the session: did it restart?)"
    elif code == p.Ack.UNSUPPORTED:
        why = f" ({answered} is a message of its own protocol, {p.PROTOCOL_MAJOR}.x)"
    elif answered in _ALWAYS_OK:
        why = f" (a robot answers {answered} OK in every mode)"
    else:
        why = ""
    return f"the robot answered {answered} with {ack_name(code)}{why}"


_REFUSED_SETPOINT: dict[int, str] = {
    p.Ack.NOT_ENABLED: "the robot is not enabled",
    p.Ack.FAULT_LATCHED: "a fault is latched on the robot",
    p.Ack.NOT_ALLOWED: "not allowed in the robot's state",
    p.Ack.INVALID: "values the robot cannot carry out",
}


def refusal_words(code: int, fault: int) -> str:
    """Why the robot refused a SETPOINT, with the fault its STATE reports named (§4.6)."""
    if not fault:
        return _REFUSED_SETPOINT[code]
    if code == p.Ack.FAULT_LATCHED:
        return f"fault {fault_name(fault)} is latched on the robot"
    return f"{_REFUSED_SETPOINT[code]}; the robot reports fault {fault_name(fault)}"


def message_name(message: p.Message) -> str:
    """A host frame's message as an answer's code names what it answers (``SETPOINT``)."""
    return (
        f"type 0x{message.type_code:02x}" if isinstance(message, p.Unknown) else message.TYPE.name
    )
