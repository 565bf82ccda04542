"""One exception tree for liftcli.

Every error the domain core raises on purpose is a :class:`LiftError`. The CLI edge turns it
into a one-line message on stderr and the exit code carried by the class:

* 2: bad input (a profile, a file, a value, a request the model cannot satisfy);
* 3: a protective stop during a session;
* 1: an internal error (a bug: anything that is not a ``LiftError``).

Subclasses also inherit the builtin that fits, so callers may catch ``ValueError`` or
``FileNotFoundError`` without knowing about liftcli.

The core knows no command-line flags. Where a message names a setting the user can change
(what to pass, which value was wrong), that part is a :class:`Remedy`: a core parameter name,
the value, and the words around it. ``str(exc)`` (what a recording stores) spells the setting in
plain words (:data:`OPTION_WORDS`); the CLI renders the same parts with its flag names
(``exc.render(spell)``, spelled by one table in ``liftcli/cli/flags.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_PROTECTIVE_STOP = 3
# stdout was closed before the command finished writing (``liftcli logs list | head -1``): the
# status a shell gives any tool killed by SIGPIPE, 128 + 13, without being killed by it
EXIT_OUTPUT_CLOSED = 141


# A core parameter name -> how the core says it in plain words (the CLI has its own table).
OPTION_WORDS: dict[str, str] = {
    "allow_extrapolation": "the extrapolation override",
    "allow_implausible": "the implausible-plan override",
    "allow_remote": "the remote-listening override",
    "armpit_limit_n": "armpit limit",
    "assume_go": "the go given in advance",
    "chest_limit_n": "chest limit",
    "duration_s": "the duration",
    "faults": "fault",
    "force": "the force option",
    "forces_path": "a comfort-forces file",
    "lean_in": "a lean-in time",
    "link": "the robot's link",
    "listen": "the listening address",
    "lower": "the lowering",
    "out": "the output file",
    "rate_hz": "rate",
    "robot_config": "the robot configuration",
    "robot_kind": "robot",
    "save": "the output file",
    "speed": "speed",
    "steps": "steps",
    "viewer": "the viewer",
}

Spell = Callable[[str], str]
"""How a renderer names a core parameter (``"duration_s"`` -> ``"--duration"``)."""


def plain_words(option: str) -> str:
    return OPTION_WORDS.get(option, option.replace("_", " "))


@dataclass(frozen=True)
class Remedy:
    """A setting a message names: what to change, or which value was wrong.

    ``option`` is a core parameter name (``"duration_s"``, ``"force"``, ``"out"``), ``value``
    the value at fault or advised, ``text`` the words with ``{option}`` and ``{value}``
    placeholders. ``plain`` is what the core says instead when no renderer spells the option
    (None: ``text`` with :data:`OPTION_WORDS`; "" drops the part, e.g. a flag in brackets).
    """

    option: str
    value: object | None = None
    text: str = "{option}"
    plain: str | None = None

    def render(self, spell: Spell | None = None) -> str:
        if spell is None and self.plain is not None:
            return self.plain.format(value=self.value)
        name = (spell or plain_words)(self.option)
        return self.text.format(option=name, value=self.value)


MessagePart = str | Remedy


def render_parts(parts: Iterable[MessagePart], spell: Spell | None = None) -> str:
    """The parts of a message joined: a :class:`Remedy` spelled by ``spell`` (None: the core's
    plain words), anything else as ``str``. Only a remedy's own ``text`` is formatted, so a
    path with braces in it is never read as a placeholder."""
    return "".join(p.render(spell) if isinstance(p, Remedy) else str(p) for p in parts)


class LiftError(Exception):
    """Root of every error liftcli raises on purpose.

    The message is given in parts: strings, and :class:`Remedy` where it names a setting.
    """

    exit_code: int = EXIT_INTERNAL

    def __init__(self, *parts: MessagePart) -> None:
        self.parts: tuple[MessagePart, ...] = parts
        if parts:
            super().__init__(render_parts(parts))
        else:
            super().__init__()

    def extend(self, *parts: MessagePart) -> None:
        """Add words to the end of the message (its parts and ``str``)."""
        self.parts = (*self.parts, *parts)
        self.args = (render_parts(self.parts),)

    @property
    def remedies(self) -> tuple[Remedy, ...]:
        return tuple(p for p in self.parts if isinstance(p, Remedy))

    def render(self, spell: Spell | None = None) -> str:
        """The one-line message with each remedy spelled by ``spell`` (the CLI's flags)."""
        return render_parts(self.parts, spell) if self.parts else str(self)


class InputError(LiftError, ValueError):
    """Bad input: the user can fix it; nothing was written."""

    exit_code = EXIT_BAD_INPUT


class ProfileError(InputError):
    """A care-receiver profile is missing, malformed or out of range."""


class ProfileNotFoundError(ProfileError, FileNotFoundError):
    def __init__(self, profile_id: str, folder: str) -> None:
        super().__init__(f"profile {profile_id!r} not found in {folder}")


class ProfileExistsError(ProfileError, FileExistsError):
    def __init__(self, path: str) -> None:
        self.path = path
        super().__init__(
            f"profile {path} already exists; ",
            Remedy("force", text="pass {option} to overwrite it"),
        )


class OutOfRangeError(InputError):
    """A value outside its accepted range; the message names field, value and range."""

    def __init__(self, field: str, value: object, low: object, high: object, unit: str) -> None:
        self.field = field
        self.value = value
        super().__init__(
            f"{field} {value} {unit} is outside the accepted range {low}-{high} {unit}"
        )


class ForcesFileError(InputError):
    """A comfort-forces file has a wrong header, row count or value."""


class InfeasibleForcesError(InputError):
    """No posture of the four-link model produces these forces."""


class InfeasiblePoseError(InputError):
    """The passive chain cannot reach or hold this chest-holder pose."""


class ConfigError(InputError):
    """A robot configuration file is malformed or inconsistent."""


class LimitViolationError(InputError):
    """A trajectory breaks the robot's axis range, speed or acceleration limits."""


class ModelError(InputError):
    """A force-model artefact or cohort file is unusable."""


class MissingDependencyError(LiftError, ImportError):
    """An optional dependency is needed for this command."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, package: str, extra: str) -> None:
        super().__init__(f"this command needs {package}: pip install 'liftcli[{extra}]'")


class ProtectiveStop(LiftError):
    """A session ended in a protective stop; the reason is recorded."""

    exit_code = EXIT_PROTECTIVE_STOP


class ProtocolError(LiftError, ValueError):
    """Bytes on the hardware link that are not a valid frame of the wire protocol."""

    exit_code = EXIT_BAD_INPUT


class LinkError(LiftError, ConnectionError):
    """The hardware link cannot be used: no port, no answer, a refused handshake.

    Raised before any motion; once a session moves, a failing link is a protective stop.
    """

    exit_code = EXIT_BAD_INPUT


class PreflightError(InputError):
    """A pre-flight check failed before any motion; the robot did not move."""


class RecordingError(InputError, OSError):
    """A recording cannot be created, read or recovered (nothing moved, or nothing to move)."""


class RobotStateError(LiftError, RuntimeError):
    """A robot was asked for what its state forbids, e.g. motion while not enabled (a bug)."""


class ViewerUnavailableError(InputError):
    """A live viewer cannot open here (no display, no viewer executable); a file still works."""


class ComfortRecordError(InputError):
    """A comfort log is damaged or edited (its chain does not hold), or a rating would be
    attached to another person's recording; the message names the file and the line."""
