"""The one table from the core's parameter names to this CLI's flags.

The core names a setting the user can change by its parameter name (a
:class:`~liftcli.errors.Remedy` in an error or a verdict); the CLI spells it here, so a flag
renamed in a command is renamed in every message with it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from liftcli.errors import LiftError

FLAGS: dict[str, str] = {
    "allow_extrapolation": "--allow-extrapolation",
    "allow_implausible": "--allow-implausible",
    "allow_remote": "--allow-remote",
    "armpit_limit_n": "--armpit-limit",
    "assume_go": "--yes",
    "chest_limit_n": "--chest-limit",
    "duration_s": "--duration",
    "faults": "--fault",
    "force": "--force",
    "forces_path": "--forces",
    "lean_in": "--lean-in",
    "link": "--port",
    "listen": "--listen",
    "lower": "--lower",
    "out": "--out",
    "rate_hz": "--rate",
    "robot_config": "--robot-config",
    "robot_kind": "--robot",
    "save": "--save",  # --out's alias, as the meshcat viewer's messages name it
    "speed": "--speed",
    "steps": "--steps",
    "viewer": "--viewer",
}


def flag(option: str) -> str:
    """The flag for a core parameter; one the table lacks (a bug its test catches) keeps the
    core's words rather than failing inside the error handler."""
    from liftcli.errors import plain_words

    return FLAGS.get(option) or plain_words(option)


def message(exc: LiftError) -> str:
    """A core error's message with its remedies spelled as this CLI's flags."""
    return exc.render(flag)
