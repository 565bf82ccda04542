"""Care-receiver profiles (liftcli.profiles): ids, ranges, files, the folder's precedence."""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import pytest
from conftest import BUNDLED_PROFILES, SUBJECTS
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli import profiles
from liftcli.errors import (
    InputError,
    OutOfRangeError,
    ProfileError,
    ProfileExistsError,
    ProfileNotFoundError,
)
from liftcli.forces.cohort import bundled_cohort_path, read_cohort_csv
from liftcli.profiles import (
    Profile,
    atomic_write_private,
    list_profiles,
    load_profile,
    load_profile_file,
    make_profile,
    parse_profile,
    profiles_dir,
    render_profile,
    save_profile,
    validate_id,
)

GOOD_IDS = ["a", "demo", "subject-1", "P_0042", "A" * 64, "0", "x-_y"]
BAD_IDS = [
    "",
    "A" * 65,
    "has space",
    "../escape",
    "a/b",
    "a.b",
    "name@example",
    "Müller",
    "tab\t",
    "new\nline",
    "-rf;ls",
]


@pytest.mark.parametrize("profile_id", GOOD_IDS)
def test_valid_ids(profile_id: str) -> None:
    assert validate_id(profile_id) == profile_id


@pytest.mark.parametrize("profile_id", BAD_IDS)
def test_bad_ids_refused(profile_id: str, tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="not valid: use 1-64 letters, digits"):
        make_profile(profile_id, 1700, 70)
    with pytest.raises(ProfileError):
        load_profile(profile_id, tmp_path)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("field", "height_mm", "weight_kg", "value", "range_"),
    [
        ("height_mm", 1199.9, 70, "1199.9 mm", "1200-2100 mm"),
        ("height_mm", 2100.1, 70, "2100.1 mm", "1200-2100 mm"),
        ("height_mm", 0, 70, "0 mm", "1200-2100 mm"),
        ("height_mm", -1700, 70, "-1700 mm", "1200-2100 mm"),
        ("height_mm", math.nan, 70, "nan mm", "1200-2100 mm"),
        ("height_mm", math.inf, 70, "inf mm", "1200-2100 mm"),
        ("weight_kg", 1700, 29.9, "29.9 kg", "30-150 kg"),
        ("weight_kg", 1700, 150.5, "150.5 kg", "30-150 kg"),
        ("weight_kg", 1700, -70, "-70 kg", "30-150 kg"),
        ("weight_kg", 1700, math.nan, "nan kg", "30-150 kg"),
    ],
)
def test_out_of_range_names_field_value_range(
    field: str, height_mm: float, weight_kg: float, value: str, range_: str
) -> None:
    with pytest.raises(OutOfRangeError) as info:
        make_profile("p1", height_mm, weight_kg)
    message = str(info.value)
    assert message == f"{field} {value} is outside the accepted range {range_}"
    assert info.value.field == field


@pytest.mark.parametrize(("height_mm", "weight_kg"), [(1200, 30), (2100, 150), (1650.5, 58.25)])
def test_range_ends_accepted(height_mm: float, weight_kg: float) -> None:
    p = make_profile("edge", height_mm, weight_kg)
    assert p.height_m == pytest.approx(height_mm / 1000, rel=1e-15)
    assert p.weight_kg == weight_kg


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"height_mm": True}, "height_mm must be a number"),
        ({"height_mm": "1700"}, "height_mm must be a number"),
        ({"weight_kg": None}, "weight_kg must be a number"),
        ({"sex": "other"}, "sex 'other' is not one of: female, male"),
        ({"note": 5}, "note must be text"),
    ],
)
def test_bad_field_types(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"height_mm": 1700, "weight_kg": 70, "sex": None, "note": ""}
    args.update(kwargs)
    with pytest.raises(ProfileError, match=match):
        make_profile("p1", **args)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# Files.

ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
notes = st.text(max_size=80)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(
    profile_id=ids,
    height_dmm=st.integers(12000, 21000),
    weight_kg=st.floats(30.0, 150.0),
    sex=st.sampled_from([None, "female", "male"]),
    note=notes,
)
def test_render_parse_round_trip(
    profile_id: str, height_dmm: int, weight_kg: float, sex: str | None, note: str
) -> None:
    """Whatever the note holds (quotes, backslashes, newlines, control characters)."""
    p = make_profile(profile_id, height_dmm / 10, weight_kg, sex, note)
    back = parse_profile(render_profile(p), "test")
    assert back == p


def test_save_is_private_and_atomic(tmp_path: Path) -> None:
    folder = tmp_path / "new" / "profiles"  # created on demand
    p = make_profile("p1", 1736, 68.8, "male", 'a "quoted" note')
    path = save_profile(p, folder)
    assert path == folder / "p1.toml"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_profile("p1", folder) == p
    assert [f.name for f in folder.iterdir()] == ["p1.toml"]  # no temporary file left


def test_mode_0600_even_with_a_permissive_umask(tmp_path: Path) -> None:
    old = os.umask(0)
    try:
        path = save_profile(make_profile("p1", 1700, 70), tmp_path)
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_failed_write_leaves_the_old_file_and_no_temporary(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = save_profile(make_profile("p1", 1700, 70), tmp_path)
    before = path.read_bytes()

    def full_disk(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(profiles.os, "fsync", full_disk)
    with pytest.raises(InputError, match=r"cannot write .*No space left on device"):
        save_profile(make_profile("p1", 1800, 80), tmp_path, force=True)
    assert path.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == ["p1.toml"]


def test_unwritable_destination_is_bad_input(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder", encoding="utf-8")
    with pytest.raises(InputError, match="cannot write"):
        save_profile(make_profile("p1", 1700, 70), blocker)
    with pytest.raises(InputError, match="cannot write"):
        atomic_write_private(blocker / "x.json", "{}")
    assert blocker.read_text(encoding="utf-8") == "not a folder"


def test_existing_profile_needs_force(tmp_path: Path) -> None:
    path = save_profile(make_profile("p1", 1700, 70), tmp_path)
    before = path.read_bytes()
    with pytest.raises(ProfileExistsError, match="already exists; pass the force option"):
        save_profile(make_profile("p1", 1800, 80), tmp_path)
    assert path.read_bytes() == before
    save_profile(make_profile("p1", 1800, 80), tmp_path, force=True)
    assert load_profile("p1", tmp_path).weight_kg == 80
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_folder_precedence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """--profiles-dir, else $LIFTCLI_PROFILES, else ./profiles."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LIFTCLI_PROFILES", raising=False)
    assert profiles_dir() == Path("profiles")
    monkeypatch.setenv("LIFTCLI_PROFILES", str(tmp_path / "env"))
    assert profiles_dir() == tmp_path / "env"
    assert profiles_dir(tmp_path / "flag") == tmp_path / "flag"
    assert profiles_dir(str(tmp_path / "flag")) == tmp_path / "flag"
    monkeypatch.setenv("LIFTCLI_PROFILES", "")
    assert profiles_dir() == Path("profiles")


BAD_FILES = {
    "not toml": ("id = \n", "not valid TOML"),
    "missing id": ("height_mm = 1700\nweight_kg = 70\n", "missing field 'id'"),
    "missing height": ('id = "p1"\nweight_kg = 70\n', "missing field 'height_mm'"),
    "missing weight": ('id = "p1"\nheight_mm = 1700\n', "missing field 'weight_kg'"),
    "unknown field": ('id = "p1"\nheight_mm = 1700\nweight_kg = 70\nname = "X"\n', "unknown"),
    "schema": ('schema = 2\nid = "p1"\nheight_mm = 1700\nweight_kg = 70\n', "schema 2"),
    "id not text": ("id = 5\nheight_mm = 1700\nweight_kg = 70\n", "id must be text"),
    "height text": ('id = "p1"\nheight_mm = "tall"\nweight_kg = 70\n', "must be a number"),
    "height range": ('id = "p1"\nheight_mm = 2500\nweight_kg = 70\n', "height_mm 2500 mm"),
    "weight range": ('id = "p1"\nheight_mm = 1700\nweight_kg = 200\n', "weight_kg 200 kg"),
    "weight nan": ('id = "p1"\nheight_mm = 1700\nweight_kg = nan\n', "weight_kg nan kg"),
    "bad sex": ('id = "p1"\nheight_mm = 1700\nweight_kg = 70\nsex = "x"\n', "sex 'x'"),
    "bad id": ('id = "a b"\nheight_mm = 1700\nweight_kg = 70\n', "not valid"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_profile_files(case: str, tmp_path: Path) -> None:
    text, match = BAD_FILES[case]
    path = tmp_path / "p1.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ProfileError, match=match) as info:
        load_profile_file(path)
    assert str(info.value).startswith(str(path))
    assert "\n" not in str(info.value).strip() or case == "not toml"


def test_missing_and_mismatched_profiles(tmp_path: Path) -> None:
    with pytest.raises(ProfileNotFoundError, match="profile 'nobody' not found in"):
        load_profile("nobody", tmp_path)
    with pytest.raises(ProfileError, match="no such file"):
        load_profile_file(tmp_path / "nobody.toml")
    (tmp_path / "alias.toml").write_text(
        'id = "other"\nheight_mm = 1700\nweight_kg = 70\n', encoding="utf-8"
    )
    with pytest.raises(ProfileError, match="holds id 'other', not 'alias'"):
        load_profile("alias", tmp_path)
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ProfileError, match="cannot read"):
        load_profile_file(tmp_path / "binary.toml")


def test_bundled_profiles() -> None:
    listing = list_profiles(BUNDLED_PROFILES)
    assert listing.invalid == ()
    by_id = {p.id: p for p in listing.profiles}
    assert {"demo", "subject1", "subject2", "subject3"} <= set(by_id)
    for subject, (height_mm, weight_kg) in SUBJECTS.items():
        p = by_id[f"subject{subject}"]
        assert (p.height_mm, p.weight_kg) == pytest.approx((height_mm, weight_kg))
    # The demo is an invented person (no sex, not one of the paper's subjects) inside the
    # bundled cohort's ranges, so the force model's own forces apply to them.
    demo = by_id["demo"]
    assert (demo.height_mm, demo.weight_kg) == pytest.approx((1740, 70))
    assert demo.sex is None
    for body in SUBJECTS.values():
        assert (demo.height_mm, demo.weight_kg) != pytest.approx(body)
    cohort = read_cohort_csv(bundled_cohort_path())
    low_h, high_h = cohort.height_range_mm
    low_w, high_w = cohort.weight_range_kg
    assert low_h < demo.height_mm < high_h and low_w < demo.weight_kg < high_w


def test_list_skips_invalid_files_with_reason(profiles_dir: Path) -> None:
    (profiles_dir / "broken.toml").write_text("id = [", encoding="utf-8")
    (profiles_dir / "tall.toml").write_text(
        'id = "tall"\nheight_mm = 2500\nweight_kg = 70\n', encoding="utf-8"
    )
    listing = list_profiles(profiles_dir)
    reasons = dict(listing.invalid)
    assert sorted(reasons) == ["broken.toml", "tall.toml"]
    assert "not valid TOML" in reasons["broken.toml"]
    assert "height_mm 2500 mm is outside the accepted range 1200-2100 mm" in reasons["tall.toml"]
    assert "demo" in {p.id for p in listing.profiles}
    with pytest.raises(ProfileError, match="does not exist"):
        list_profiles(profiles_dir / "missing")


def test_list_skips_a_file_whose_id_is_not_its_name(profiles_dir: Path) -> None:
    """Listed by the id inside, a profile nobody could use: `profile show other` said not
    found, `profile show mismatch` said it holds id 'other'."""
    (profiles_dir / "mismatch.toml").write_text(
        'id = "other"\nheight_mm = 1700\nweight_kg = 70\n', encoding="utf-8"
    )
    listing = list_profiles(profiles_dir)
    assert "other" not in {p.id for p in listing.profiles}
    assert dict(listing.invalid) == {
        "mismatch.toml": f"{profiles_dir / 'mismatch.toml'}: holds id 'other', not 'mismatch'"
    }


def test_profile_to_dict() -> None:
    p = Profile("p1", 1.736, 68.8, "male", "n")
    assert p.to_dict() == {
        "id": "p1",
        "height_mm": 1736,
        "weight_kg": 68.8,
        "sex": "male",
        "note": "n",
    }
    assert isinstance(p.to_dict()["height_mm"], int)
