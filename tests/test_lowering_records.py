"""A lowering read back as its keyframes are named: its plan's forces at C0..C4 (its knots run
C4 to C0), its phases at its own times (C3-C4 first), and a rating of them either way round
(``C4-C3``, as the lowering runs it, is ``C3-C4``). Found reading a person's history: a
lowering's forces were listed backwards (C4 as C0), so a lift and its lowering, planned with
the same forces, showed +38 % at C1 between them, and ``review`` put the lowering's C3 peak
under C1-C2."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from typer.testing import CliRunner, Result

from liftcli.cli.app import app
from liftcli.comfort.records import ComfortLog, Rating
from liftcli.mechanics.trajectory import knot_times_s
from liftcli.pipeline import plan

DURATION_S = 15.0


def invoke(*args: str) -> Result:
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def lift_and_lowering(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """demo's lift, then its lowering, both on the model's forces (one plan, two directions)."""
    root = tmp_path_factory.mktemp("lowering")
    profiles = root / "profiles"
    shutil.copytree(BUNDLED_PROFILES, profiles)
    paths = []
    for name, extra in (("1-lift", ()), ("2-lower", ("--lower",))):
        out = root / "logs" / "demo" / f"{name}.mcap"
        result = invoke(
            *("session", "run", "demo", "--robot", "mock", "--speed", "max", "--quiet"),
            *("--duration", str(DURATION_S), "--out", str(out), "--profiles-dir", str(profiles)),
            *extra,
        )
        assert result.exit_code == 0, result.stderr
        paths.append(out)
    model = plan("demo", profiles_folder=profiles, duration_s=DURATION_S).source.forces
    return {"root": root, "profiles": profiles, "lift": paths[0], "lower": paths[1], "model": model}


@pytest.mark.slow
def test_history_lists_a_lowerings_forces_at_c0_to_c4(lift_and_lowering: dict[str, Any]) -> None:
    d = lift_and_lowering
    result = invoke(
        *("review", "history", "demo", "--json", "--profiles-dir", str(d["profiles"])),
        *("--logs-dir", str(d["root"] / "logs")),
    )
    assert result.exit_code == 0, result.stderr
    lift, lower = json.loads(result.stdout)["lifts"]
    assert (lift["direction"], lower["direction"]) == ("lift", "lower")
    for doc in (lift, lower):
        assert [k["posture"] for k in doc["forces"]] == [0, 1, 2, 3, 4]
        assert [k["chest_n"] for k in doc["forces"]] == pytest.approx(
            [f.chest_n for f in d["model"]]
        )
        assert [k["armpit_n"] for k in doc["forces"]] == pytest.approx(
            [f.armpit_n for f in d["model"]]
        )
    change = lower["change"]
    assert change["forces_changed"] is False
    assert all(k["chest_n"] == 0.0 and k["armpit_n"] == 0.0 for k in change["keyframes"])
    assert lower["chest_n_per_phase"] == pytest.approx(lift["chest_n_per_phase"])


@pytest.mark.slow
def test_a_lowerings_review_names_its_phases_at_its_own_times(
    lift_and_lowering: dict[str, Any],
) -> None:
    """The lowering passes C4 at 0 s and C0 at the end: C3-C4 is its first phase, from 0 s to
    C3's time, T - t3; its peak chest force is the lift's C3-C4's, within the mock's noise."""
    d = lift_and_lowering
    docs = {}
    for which in ("lift", "lower"):
        result = invoke("review", str(d[which]), "--json", "--profiles-dir", str(d["profiles"]))
        assert result.exit_code == 0, result.stderr
        docs[which] = json.loads(result.stdout)
    phases = docs["lower"]["phases"]
    t = knot_times_s(DURATION_S)
    assert [p["phase"] for p in phases] == ["C3-C4", "C2-C3", "C1-C2", "C0-C1"]
    bounds = [DURATION_S - x for x in reversed(t)]
    assert [p["t_start_s"] for p in phases] == pytest.approx(bounds[:-1])
    assert [p["t_end_s"] for p in phases] == pytest.approx(bounds[1:])
    lift_by = {p["phase"]: p for p in docs["lift"]["phases"]}
    for p in phases:  # the same two keyframes' forces, travelled the other way
        lifted = lift_by[p["phase"]]["chest_n"]["mean"]
        assert p["chest_n"]["mean"] == pytest.approx(lifted, rel=0.1)


@pytest.mark.slow
def test_compare_of_a_lift_and_its_lowering_finds_the_same_planned_forces(
    lift_and_lowering: dict[str, Any],
) -> None:
    d = lift_and_lowering
    result = invoke(
        "review", "compare", str(d["lift"]), str(d["lower"]), "--json",
        "--profiles-dir", str(d["profiles"]),
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["reference"]["planned_forces_deviation_percent"] == {"chest": 0.0, "armpit": 0.0}
    assert any("A is a lift and B a lowering" in note for note in doc["notes"])


@pytest.mark.slow
def test_a_lowering_is_rated_by_its_phases_either_way_round(
    lift_and_lowering: dict[str, Any], tmp_path: Path
) -> None:
    d = lift_and_lowering
    profiles = tmp_path / "profiles"
    shutil.copytree(d["profiles"], profiles)
    result = invoke(
        "review", "rate", str(d["lower"]), "--overall", "6", "--chest", "C4-C3=less",
        "--armpit", "c1-c0=more", "--profiles-dir", str(profiles),
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    [rating] = [e for e in ComfortLog(profiles, "demo").entries() if e.kind == "rating"]
    assert isinstance(rating.body, Rating)
    assert rating.body.chest == {"C3-C4": "less"}
    assert rating.body.armpit == {"C0-C1": "more"}
