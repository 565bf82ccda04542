"""``review history ID``: a person's lifts in time order with their ratings, forces, forces'
origin and what changed; and ``review compare`` between the model's first lift and a tuned
one (the paper's Tables 6 and 7)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES
from typer.testing import CliRunner, Result

from liftcli.cli.app import app
from liftcli.comfort.records import ComfortLog, Rating, Tuning, recording_ref
from liftcli.mechanics.statics import ComfortForces
from liftcli.pipeline import plan

# Every test here is `slow`: each needs the module's three mock lifts (``person``).

DURATION = "15"
HISTORY_KEYS = (
    *("format", "format_version", "profile_id", "logs_folder", "comfort_log"),
    *("rating_problem", "lifts", "ratings_without_recording", "skipped"),
)
LIFT_KEYS = (
    *("lift", "path", "sha256", "session_id", "started_utc", "direction", "outcome"),
    *("forces_origin", "forces_from", "tuning", "forces", "chest_n_per_phase", "rating"),
    *("change", "lean_s", "sit_back_s"),
)


def invoke(*args: str) -> Result:
    return CliRunner().invoke(app, list(args))


def run(root: Path, name: str) -> Path:
    out = root / "logs" / "demo" / f"{name}.mcap"
    result = invoke(
        *("session", "run", "demo", "--robot", "mock", "--speed", "max", "--quiet"),
        *("--duration", DURATION, "--out", str(out), "--profiles-dir", str(root / "profiles")),
    )
    assert result.exit_code == 0, result.stderr
    return out


def scaled(
    forces: tuple[ComfortForces, ...], chest: dict[int, float], armpit: dict[int, float]
) -> tuple[ComfortForces, ...]:
    return tuple(
        dataclasses.replace(
            f, chest_n=f.chest_n * chest.get(k, 1.0), armpit_n=f.armpit_n * armpit.get(k, 1.0)
        )
        for k, f in enumerate(forces)
    )


@pytest.fixture(scope="module")
def person(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Three rated lifts of demo: the model's, then two personal tunings (accepted in the log
    by hand, so that the forces are known exactly). The files' names sort against their time
    order (z, m, a)."""
    root = tmp_path_factory.mktemp("person")
    profiles = root / "profiles"
    shutil.copytree(BUNDLED_PROFILES, profiles)
    log = ComfortLog(profiles, "demo")
    model = plan("demo", profiles_folder=profiles, duration_s=float(DURATION)).source.forces
    first = run(root, "z")
    r1 = log.rate(Rating(recording_ref(first), 4, {"C1-C2": "more"}, {}), by="nurse-a")
    tuned1 = scaled(model, {1: 1.05, 2: 1.05}, {})
    t1 = log.accept_tuning(
        Tuning(tuned1, "model:x", (r1.seq,), (recording_ref(first).sha256,), "5 %"), by="nurse-a"
    )
    second = run(root, "m")
    ref2 = recording_ref(second)
    log.rate(Rating(ref2, 6, {}, {"C3-C4": "more"}), by="nurse-a")
    r2 = log.rate(Rating(ref2, 7, {}, {"C3-C4": "more"}, "asked again"), by="nurse-b")
    tuned2 = scaled(tuned1, {}, {3: 1.1, 4: 1.1})
    t2 = log.accept_tuning(
        Tuning(tuned2, f"personal:{t1.seq}", (r2.seq,), (ref2.sha256,), "5 %"), by="nurse-b"
    )
    third = run(root, "a")
    log.rate(Rating(recording_ref(third), 9, {}, {}), by="nurse-b")
    return {
        "root": root,
        "profiles": profiles,
        "paths": [first, second, third],
        "forces": [model, tuned1, tuned2],
        "tunings": [t1.seq, t2.seq],
    }


def history(person: dict[str, Any], *extra: str) -> Result:
    return invoke(
        "review", "history", "demo", "--profiles-dir", str(person["profiles"]),
        "--logs-dir", str(person["root"] / "logs"), *extra,
    )  # fmt: skip


@pytest.mark.slow
def test_history_json_lists_the_lifts_in_time_order(person: dict[str, Any]) -> None:
    result = history(person, "--json")
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert sorted(doc) == sorted(HISTORY_KEYS)
    assert doc["format"] == "liftcli-history" and doc["format_version"] == 1
    assert doc["rating_problem"] is None and doc["skipped"] == []
    lifts = doc["lifts"]
    assert [x["path"] for x in lifts] == [str(p) for p in person["paths"]]  # z, m, a
    assert [x["lift"] for x in lifts] == [1, 2, 3]
    assert sorted(lifts[0]) == sorted(LIFT_KEYS)
    assert [x["outcome"] for x in lifts] == ["completed"] * 3
    assert [x["rating"]["overall"] for x in lifts] == [4, 7, 9]
    assert lifts[1]["rating"]["supersedes"]["overall"] == 6
    assert lifts[1]["rating"]["by"] == "nurse-b" and lifts[1]["rating"]["note"] == "asked again"
    t1, t2 = person["tunings"]
    assert lifts[0]["forces_origin"].startswith("model:") and lifts[0]["tuning"] is None
    assert [x["forces_origin"] for x in lifts[1:]] == [f"personal:{t1}", f"personal:{t2}"]
    assert lifts[2]["tuning"]["entry"] == t2 and lifts[2]["tuning"]["by"] == "nurse-b"
    assert lifts[2]["tuning"]["started_from"] == f"personal:{t1}"
    assert "tuned from 1 rated lift" in lifts[1]["forces_from"]
    for x, forces in zip(lifts, person["forces"], strict=True):
        assert [k["chest_n"] for k in x["forces"]] == pytest.approx([f.chest_n for f in forces])
        assert [k["armpit_n"] for k in x["forces"]] == pytest.approx([f.armpit_n for f in forces])
        per_phase = [(a.chest_n + b.chest_n) / 2 for a, b in itertools.pairwise(forces)]
        assert list(x["chest_n_per_phase"].values()) == pytest.approx(per_phase)
        assert list(x["chest_n_per_phase"]) == ["C0-C1", "C1-C2", "C2-C3", "C3-C4"]


@pytest.mark.slow
def test_history_says_what_changed_from_the_lift_before(person: dict[str, Any]) -> None:
    lifts = json.loads(history(person, "--json").stdout)["lifts"]
    assert lifts[0]["change"] is None
    model, tuned1, _ = person["forces"]
    change = lifts[1]["change"]
    assert change["from_lift"] == 1 and change["forces_changed"] is True
    assert change["forces_origin_before"].startswith("model:")
    keyframes = change["keyframes"]
    assert [k["posture"] for k in keyframes] == [0, 1, 2, 3, 4]
    assert [k["chest_pct"] for k in keyframes] == pytest.approx([0, 5, 5, 0, 0], abs=1e-9)
    assert keyframes[1]["chest_n"] == pytest.approx(tuned1[1].chest_n - model[1].chest_n)
    assert all(k["armpit_n"] == 0.0 for k in keyframes)
    later = lifts[2]["change"]["keyframes"]
    assert [k["armpit_pct"] for k in later] == pytest.approx([0, 0, 0, 10, 10], abs=1e-9)
    assert all(k["chest_n"] == pytest.approx(0.0) for k in later)


@pytest.mark.slow
def test_history_table_and_plot(person: dict[str, Any]) -> None:
    result = history(person)
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert out.startswith("demo: 3 lifts in ")
    assert "overall 4/10; chest: C1-C2 more; armpits: right" in out
    assert "overall 7/10; chest: right; armpits: C3-C4 more; note: asked again" in out
    assert "(entry 4, corrects 3)" in out
    t1, _ = person["tunings"]
    assert f"personal:{t1}: tuned from 1 rated lift" in out
    assert ", +5.0 %)" in out  # the chest at C1 and C2 of lift 2
    assert ", +10.0 %)" in out  # the armpit at C3 and C4 of lift 3
    assert "overall rating (0-10)" in out and "planned chest force per phase (N)" in out
    assert out.index("z.mcap") < out.index("m.mcap") < out.index("a.mcap")


def test_the_history_plots_span_every_lift_and_tell_the_phases_apart() -> None:
    """Lifts 1 and 2 rated, 3 and 4 not: the rating plot spans all four lifts as the force
    plot does (it had spanned the rated ones only, so its line seemed to reach lift 4), and
    the four phases are drawn with their numbers as markers (the plots have no colour)."""
    from types import SimpleNamespace

    from liftcli.cli.review import render_history_plot

    def lift(n: int, overall: int | None) -> SimpleNamespace:
        rating = None if overall is None else SimpleNamespace(overall=overall)
        chest = (200.0 + n, 220.0 + n, 240.0 + n, 260.0 + n)
        return SimpleNamespace(
            number=n, comfort=SimpleNamespace(rating=rating), chest_per_phase_n=chest
        )

    h = SimpleNamespace(lifts=[lift(1, 5), lift(2, 7), lift(3, None), lift(4, None)])
    import re

    out = re.sub(r"\x1b\[[0-9;]*m", "", render_history_plot(h, 100, 30))  # type: ignore[arg-type]
    ticks = [line.split() for line in out.splitlines() if line.split() == ["1", "2", "3", "4"]]
    assert len(ticks) == 2, out  # both plots: lifts 1 to 4
    for marker, phase in zip("1234", ("C0-C1", "C1-C2", "C2-C3", "C3-C4"), strict=True):
        assert f"{marker}{marker} {phase}" in out, out


@pytest.mark.slow
def test_history_of_a_damaged_log(person: dict[str, Any], tmp_path: Path) -> None:
    """One line says the log is damaged; the lifts are listed, with no rating."""
    copy = dict(person)
    copy["profiles"] = tmp_path / "profiles"
    shutil.copytree(person["profiles"], copy["profiles"])
    log = copy["profiles"] / "demo.comfort.jsonl"
    log.write_text(log.read_text().replace('"overall": 4', '"overall": 5', 1))
    result = history(copy, "--json")
    assert result.exit_code == 0
    (line,) = result.stderr.strip().splitlines()
    assert "no rating shown" in line and "line 1 was changed" in line
    doc = json.loads(result.stdout)
    assert "line 1" in doc["rating_problem"]
    assert [x["rating"] for x in doc["lifts"]] == [None] * 3
    assert [x["tuning"] for x in doc["lifts"]] == [None] * 3  # nothing read from the log
    result = history(copy)
    assert result.exit_code == 0 and "overall 4/10" not in result.stdout
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_history_skips_what_is_not_the_persons(person: dict[str, Any], tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    shutil.copytree(person["root"] / "logs", logs)
    (logs / "demo" / "z.mcap").unlink()  # a rated recording that is gone
    (logs / "demo" / "notes.mcap").write_bytes(b"not mcap")
    copy = {**person, "root": tmp_path}
    shutil.copytree(person["profiles"], tmp_path / "profiles")
    copy["profiles"] = tmp_path / "profiles"
    doc = json.loads(history(copy, "--json").stdout)
    assert [Path(x["path"]).name for x in doc["lifts"]] == ["m.mcap", "a.mcap"]
    assert [Path(s["path"]).name for s in doc["skipped"]] == ["notes.mcap"]
    (gone,) = doc["ratings_without_recording"]
    assert gone["recording"] == "z.mcap" and gone["overall"] == 4
    # a lift's change is from the lift before it in this history
    assert doc["lifts"][1]["change"]["from_lift"] == 1


@pytest.mark.slow
def test_history_of_nobody_and_of_no_lift(person: dict[str, Any], tmp_path: Path) -> None:
    result = invoke("review", "history", "nobody", "--profiles-dir", str(person["profiles"]))
    assert result.exit_code == 2 and "nobody" in result.stderr
    result = invoke("review", "history", "subject1", "--profiles-dir", str(person["profiles"]),
                    "--logs-dir", str(tmp_path))  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert "subject1: 0 lifts" in result.stdout and "no recordings of subject1" in result.stdout


@pytest.mark.slow
def test_review_compare_the_models_first_lift_and_the_tuned_one(person: dict[str, Any]) -> None:
    """A: the model's first lift, B: the tuned one (the person's reference): the paper's
    deviations, and which is which."""
    import numpy as np

    from liftcli.replay.review import deviation_percent

    first, _, tuned = person["paths"]
    args = ("review", "compare", str(first), str(tuned), "--profiles-dir", str(person["profiles"]))
    result = invoke(*args, "--json")
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    _, t2 = person["tunings"]
    assert doc["forces_origin"].startswith("model:")
    assert doc["reference"]["forces_origin"] == f"personal:{t2}"
    assert doc["notes"][1].startswith("forces: A model:") and f"B personal:{t2}" in doc["notes"][1]
    assert doc["rating"]["overall"] == 4 and doc["reference"]["rating"]["overall"] == 9
    devs = doc["reference"]["deviation_percent"]
    assert set(devs) == {"x", "y", "alpha", "chest"} and all(v > 0 for v in devs.values())
    planned = doc["reference"]["planned_forces_deviation_percent"]
    model, _, tuned2 = person["forces"]
    for part in ("chest", "armpit"):
        a = np.array([getattr(f, f"{part}_n") for f in model])
        r = np.array([getattr(f, f"{part}_n") for f in tuned2])
        assert planned[part] == pytest.approx(deviation_percent(a, r))
    result = invoke(*args)
    assert result.exit_code == 0, result.stderr
    out = " ".join(result.stdout.split())
    assert "comfort (A): overall 4/10" in out and "comfort (B): overall 9/10" in out
    assert "(the force model's)" in out and "(the person's tuned forces" in out
    assert "planned forces at C0-C4 (Table 7)" in out and "average deviation" in out
