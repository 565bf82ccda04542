"""One exception tree for liftcli.

Every error the domain core raises on purpose is a :class:`LiftError`. The CLI edge turns it
into a one-line message on stderr and the exit code carried by the class:

* 2: bad input (a profile, a file, a value, a request the model cannot satisfy);
* 3: a protective stop during a session;
* 1: an internal error (a bug: anything that is not a ``LiftError``).

Subclasses also inherit the builtin that fits, so callers may catch ``ValueError`` or
``FileNotFoundError`` without knowing about liftcli.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_PROTECTIVE_STOP = 3


class LiftError(Exception):
    """Root of every error liftcli raises on purpose."""

    exit_code: int = EXIT_INTERNAL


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
        super().__init__(f"profile {path} already exists; pass --force to overwrite it")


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
    """A live viewer cannot open here (no display, no viewer executable); ``--out`` still works."""
