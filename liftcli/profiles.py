"""Care-receiver profiles: pseudonymous id, height, weight; TOML files readable by owner only.

A profile file (``profiles/ID.toml``)::

    schema = 1
    id = "demo"
    height_mm = 1736
    weight_kg = 68.8
    sex = "male"          # optional: female or male
    note = "..."          # optional, free text; keep names and other identifiers out

Writes go through :mod:`liftcli.fileio`: atomic, race-free (of two ``profile create`` of one id
exactly one wins), never over an existing profile without ``force``, mode 0600, since a
profile holds health data. A profile file larger than :data:`MAX_PROFILE_BYTES` is refused
before it is read. A new profile's id does not start with ``-`` (the command line would read
it as an option, so it could not be shown or used) and its note holds no control characters
(they would act on the terminal that shows it); files made by hand with either still load.
"""

from __future__ import annotations

import math
import os
import re
import stat
import tomllib
from dataclasses import dataclass
from pathlib import Path

from liftcli import fileio
from liftcli.errors import (
    OutOfRangeError,
    ProfileError,
    ProfileExistsError,
    ProfileNotFoundError,
)

SCHEMA_VERSION = 1
ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
MAX_PROFILE_BYTES = fileio.MIB  # a profile is a few hundred bytes; anything this big is not one
HEIGHT_RANGE_MM = (1200, 2100)
WEIGHT_RANGE_KG = (30, 150)
SEXES = ("female", "male")
PROFILES_ENV = "LIFTCLI_PROFILES"
_KEYS = {"schema", "id", "height_mm", "weight_kg", "sex", "note"}


@dataclass(frozen=True)
class Profile:
    id: str
    height_m: float
    weight_kg: float
    sex: str | None = None
    note: str = ""

    @property
    def height_mm(self) -> float:
        return self.height_m * 1000.0

    def to_dict(self) -> dict[str, object]:
        d: dict[str, object] = {
            "id": self.id,
            "height_mm": _mm_value(self.height_mm),
            "weight_kg": self.weight_kg,
        }
        if self.sex:
            d["sex"] = self.sex
        if self.note:
            d["note"] = self.note
        return d


def _mm_value(height_mm: float) -> float | int:
    rounded = round(height_mm, 6)
    return int(rounded) if rounded == int(rounded) else rounded


def validate_id(profile_id: str) -> str:
    if not ID_PATTERN.fullmatch(profile_id):
        raise ProfileError(
            f"profile id {profile_id!r} is not valid: use 1-64 letters, digits, '-' or '_'"
        )
    return profile_id


def check_new_profile(profile: Profile) -> None:
    """What a profile being created must not hold, beyond :func:`make_profile`'s checks:

    * an id starting with '-': every command would read it as an option, so the profile
      could never be shown or lifted;
    * a control character in the note (an escape sequence, a carriage return, a tab or new
      line, a bidirectional override): it would act on the terminal that shows the note.

    Files made by hand with either still load; the CLI escapes notes when it shows them.
    """
    if profile.id.startswith("-"):
        raise ProfileError(
            f"profile id {profile.id!r} is not valid: it starts with '-', which the command "
            "line reads as an option; start it with a letter, a digit or '_'"
        )
    if fileio.has_control_characters(profile.note):
        raise ProfileError(
            f"note {fileio.printable(profile.note)!r} holds a control character (a tab, a new "
            "line, an escape): write it as one line of plain text"
        )


def _number(field: str, value: object, low: float, high: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProfileError(f"{field} must be a number, got {value!r}")
    if not math.isfinite(value) or not low <= value <= high:
        raise OutOfRangeError(field, value, low, high, unit)
    return float(value)


def make_profile(
    profile_id: str,
    height_mm: float,
    weight_kg: float,
    sex: str | None = None,
    note: str = "",
) -> Profile:
    """Validate and build a profile; the only way a Profile should be constructed from input.

    A note may hold anything here (a file edited by hand may); :func:`save_profile` refuses
    what a new profile must not hold.
    """
    validate_id(profile_id)
    h = _number("height_mm", height_mm, *HEIGHT_RANGE_MM, "mm")
    w = _number("weight_kg", weight_kg, *WEIGHT_RANGE_KG, "kg")
    if sex is not None and sex not in SEXES:
        raise ProfileError(f"sex {sex!r} is not one of: {', '.join(SEXES)}")
    if not isinstance(note, str):
        raise ProfileError(f"note must be text, got {note!r}")
    return Profile(profile_id, h / 1000.0, w, sex, note)


def profiles_dir(explicit: str | Path | None = None) -> Path:
    """``--profiles-dir``, else $LIFTCLI_PROFILES, else ./profiles."""
    if explicit:
        return Path(explicit)
    env = os.environ.get(PROFILES_ENV)
    return Path(env) if env else Path("profiles")


def profile_path(folder: Path, profile_id: str) -> Path:
    return folder / f"{validate_id(profile_id)}.toml"


def parse_profile(text: str, source: str) -> Profile:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{source}: not valid TOML ({exc})") from None
    except RecursionError:  # tomllib parses nested arrays and tables by recursion
        raise ProfileError(f"{source}: not valid TOML (nested too deeply)") from None
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise ProfileError(f"{source}: unknown field {unknown[0]!r}")
    for key in ("id", "height_mm", "weight_kg"):
        if key not in data:
            raise ProfileError(f"{source}: missing field {key!r}")
    if data.get("schema", SCHEMA_VERSION) != SCHEMA_VERSION:
        raise ProfileError(f"{source}: schema {data['schema']!r} is not supported (expected 1)")
    if not isinstance(data["id"], str):
        raise ProfileError(f"{source}: id must be text")
    try:
        return make_profile(
            data["id"], data["height_mm"], data["weight_kg"], data.get("sex"), data.get("note", "")
        )
    except (ProfileError, OutOfRangeError) as exc:  # name the file; `profile list` skips it
        raise ProfileError(f"{source}: {exc}") from None


def load_profile_file(path: str | Path) -> Profile:
    p = Path(path)
    try:
        text = fileio.read_text_capped(p, MAX_PROFILE_BYTES, "profile")
    except fileio.FileAccessError as exc:
        raise ProfileError(str(exc)) from None
    return parse_profile(text, str(p))


def exposure_problem(path: str | Path) -> str | None:
    """Why ``path`` is not private (owner-only), or None when it is.

    A profile holds health data, so any read or write permission for the group or for others
    is a problem worth a warning (not an error: the data is still valid). A file that cannot be
    examined is left to the reader to report.
    """
    p = Path(path)
    try:
        mode = stat.S_IMODE(p.stat().st_mode)
    except OSError:
        return None
    if os.name != "posix" or not mode & 0o066:
        return None
    access = " and ".join(
        word for word, bits in (("readable", 0o044), ("writable", 0o022)) if mode & bits
    )
    return f"{access} by others (mode {mode:04o}): it holds health data; chmod 600 {p}"


def load_profile(profile_id: str, folder: Path) -> Profile:
    path = profile_path(folder, profile_id)
    if not path.exists():
        raise ProfileNotFoundError(profile_id, str(folder))
    profile = load_profile_file(path)
    if profile.id != profile_id:
        raise ProfileError(f"{path}: holds id {profile.id!r}, not {profile_id!r}")
    return profile


def _toml_string(value: str) -> str:
    out = ['"']
    for ch in value:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def render_profile(profile: Profile) -> str:
    lines = [
        "# liftcli care-receiver profile (pseudonymous; holds health data: keep it private)",
        f"schema = {SCHEMA_VERSION}",
        f"id = {_toml_string(profile.id)}",
        f"height_mm = {_mm_value(profile.height_mm)!r}",
        f"weight_kg = {profile.weight_kg!r}",
    ]
    if profile.sex:
        lines.append(f"sex = {_toml_string(profile.sex)}")
    if profile.note:
        lines.append(f"note = {_toml_string(profile.note)}")
    return "\n".join(lines) + "\n"


def atomic_write_private(path: Path, text: str, *, force: bool = False) -> None:
    """Write ``text`` to ``path`` with :func:`liftcli.fileio.create_file`: atomic, mode 0600,
    never leaving a partial file, never over an existing file unless ``force``; missing
    folders are created. A path that cannot be written is :class:`InputError` (exit 2)."""
    fileio.create_file(path, text, force=force, make_folder=True)


def save_profile(profile: Profile, folder: Path, *, force: bool = False) -> Path:
    """Write ``folder/ID.toml`` (refusing what :func:`check_new_profile` refuses); of two
    processes creating one id at once, exactly one wins and the other gets
    :class:`ProfileExistsError`."""
    check_new_profile(profile)
    path = profile_path(folder, profile.id)
    try:
        atomic_write_private(path, render_profile(profile), force=force)
    except fileio.OutputExistsError:
        raise ProfileExistsError(str(path)) from None
    return path


@dataclass(frozen=True)
class ProfileListing:
    profiles: tuple[Profile, ...]
    invalid: tuple[tuple[str, str], ...]  # (file name, reason)


def list_profiles(folder: Path) -> ProfileListing:
    """Every ``*.toml`` profile in ``folder``; a file that is not a valid profile (a FIFO, a
    folder, garbage) is listed in ``invalid`` with the reason, never read blocking."""
    if not folder.is_dir():
        raise ProfileError(f"profile folder {folder} does not exist")
    good: list[Profile] = []
    bad: list[tuple[str, str]] = []
    try:
        paths = sorted(folder.glob("*.toml"))
    except OSError as exc:
        raise ProfileError(f"cannot read profile folder {folder}: {fileio.reason(exc)}") from None
    for path in paths:
        try:
            profile = load_profile_file(path)
        except ProfileError as exc:
            bad.append((path.name, str(exc)))
            continue
        if path.stem != profile.id:
            # `profile show`, `session run` and the rest find a profile by its file's name:
            # listed by the id inside, it would be one nobody can use
            bad.append((path.name, f"{path}: holds id {profile.id!r}, not {path.stem!r}"))
            continue
        good.append(profile)
    return ProfileListing(tuple(good), tuple(bad))
