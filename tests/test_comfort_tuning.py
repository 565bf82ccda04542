"""Personal tuning (``liftcli.comfort.tuning``, ``liftcli profile tune``): bounded steps the
verdict accepts, no change for a lift rated right everywhere, a staircase that lowers what is
asked and halves on a reversal, and the personal forces planned by default afterwards."""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import pytest
from conftest import assert_bad_input
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.comfort import tuning
from liftcli.comfort.phases import PHASES
from liftcli.comfort.records import ComfortLog, Rating, RecordingRef
from liftcli.pipeline import plan, plan_request
from liftcli.profiles import make_profile, save_profile
from liftcli.robotconfig import load_robot_config

_count = 0


def rate(
    folder: Path,
    profile_id: str = "demo",
    *,
    chest: dict[str, str] | None = None,
    armpit: dict[str, str] | None = None,
    started: str | None = None,
    direction: str = "lift",
) -> int:
    """A rating of a lift that started now (after any tuning accepted so far)."""
    global _count
    _count += 1
    ref = RecordingRef(
        sha256=f"{_count:064x}",
        name=f"lift{_count}.mcap",
        session_id=f"s{_count}",
        started_utc=started or datetime.now(UTC).isoformat(),
        direction=direction,
        profile_id=profile_id,
    )
    rating = Rating(ref, 5, dict(chest or {}), dict(armpit or {}))  # type: ignore[arg-type]
    return ComfortLog(folder, profile_id).rate(rating, by="nurse-a").seq


def chest(forces: tuple, k: int) -> float:
    return float(forces[k].chest_n)


# ---------------------------------------------------------------------------------------------
# The core.


def test_nothing_rated_proposes_nothing(profiles_dir: Path) -> None:
    p = tuning.propose("demo", profiles_folder=profiles_dir)
    assert not p.changed and p.after == p.before and p.used == ()
    assert p.started_from.startswith("model:")
    assert "nothing to tune" in p.notes[-1]
    with pytest.raises(tuning.InputError, match="changes nothing"):
        tuning.accept(p, by="nurse-a", profiles_folder=profiles_dir)


def test_right_everywhere_proposes_no_change(profiles_dir: Path) -> None:
    rate(profiles_dir, chest={"C1-C2": "less"}, started="2026-01-01T10:00:00+00:00")
    rate(profiles_dir, started="2026-01-02T10:00:00+00:00")  # right everywhere
    p = tuning.propose("demo", profiles_folder=profiles_dir)
    assert not p.changed and p.after == p.before
    assert p.holder_shift_m == (0.0,) * 5
    assert "right everywhere" in p.notes[-1]
    assert p.verdict.ok


def test_a_cell_at_the_end_of_the_range_says_no_answer_moves_it_and_what_to_do() -> None:
    """A person who keeps asking for less where the lift is already felt at -29.5 % of the
    model's: the range the tuning searches ends at -30 %, so no answer can move the cell. The
    note says so and what a clinician does; it does not promise that the next answer decides."""
    notes: list[str] = []
    answers = [(-1, 0.0), (-1, -0.15), (-1, -0.25), (-1, -0.295)]
    cell, moves = tuning._cell("chest", "C1-C2", answers, -1, -0.295, notes)
    assert not moves and cell.factor_after == cell.factor_before == -0.295
    [note] = notes
    assert "at the end of the range the tuning searches (±30% of the model's)" in note
    assert "no later answer will move it further" in note
    assert "a forces file for the session" in note and "retrained on them" in note
    assert "the next lift's answer decides" not in note


def test_a_cell_the_history_places_on_the_other_side_waits_for_the_next_answer() -> None:
    """Three "more" and then one "less" at +10 %: the history places the comfortable force
    above, so the lone "less" is not followed, and the next lift's answer decides."""
    notes: list[str] = []
    answers = [(1, 0.0), (1, 0.05), (1, 0.08), (-1, 0.10)]
    cell, moves = tuning._cell("armpit", "C2-C3", answers, -1, 0.10, notes)
    assert not moves and cell.factor_after == 0.10
    [note] = notes
    assert "the next lift's answer decides" in note and "end of the range" not in note


@pytest.mark.slow
def test_repeated_less_lowers_and_a_reversal_halves_the_step(profiles_dir: Path) -> None:
    rate(profiles_dir, chest={"C1-C2": "less"}, started="2026-01-01T10:00:00+00:00")
    first = tuning.propose("demo", profiles_folder=profiles_dir)
    model = first.before
    assert first.changed and first.verdict.ok
    for k in (1, 2):  # the phase's two keyframes come down, by at most the bound
        assert chest(first.after, k) < chest(model, k)
        assert chest(model, k) - chest(first.after, k) <= tuning.STEP_BOUND * chest(model, k) + 1e-9
    # what was not named is felt as it was: the armpits, whose felt force a chest change
    # moves, and the chest's other phases, which share C1 and C2 with C1-C2
    for c in first.cells:
        if (c.part, c.phase) != ("chest", "C1-C2"):
            assert c.factor_after == pytest.approx(c.factor_before, abs=0.015), c
    (named,) = [c for c in first.cells if c.answer != "right"]
    assert -tuning.STEP_BOUND - 0.01 <= named.factor_after <= named.factor_before - 0.1
    assert [(f.foot_x_n, f.foot_y_n) for f in first.after] == [
        (f.foot_x_n, f.foot_y_n) for f in model
    ]
    tuning.accept(first, by="nurse-b", profiles_folder=profiles_dir)

    def phase_step(p: tuning.Proposal) -> float:
        (cell,) = [c for c in p.cells if c.part == "chest" and c.phase == "C1-C2"]
        return cell.factor_after - cell.factor_before

    rate(profiles_dir, chest={"C1-C2": "less"})  # on the tuned forces: still too much
    second = tuning.propose("demo", profiles_folder=profiles_dir)
    assert second.started_from.startswith("personal:")
    for k in (1, 2):
        assert chest(second.after, k) < chest(second.before, k)
    tuning.accept(second, by="nurse-b", profiles_folder=profiles_dir)

    rate(profiles_dir, chest={"C1-C2": "more"})  # overshot: the reversal
    third = tuning.propose("demo", profiles_folder=profiles_dir)
    assert phase_step(third) > 0  # back up ...
    assert phase_step(third) <= abs(phase_step(second)) / 2 + 0.01  # ... by half the step
    assert [e.seq for e in third.used] == [1, 3, 5]  # the whole history


@pytest.mark.slow  # over 0.3 s of CPU
def test_the_same_answers_are_not_used_twice(profiles_dir: Path) -> None:
    """Accepting, then proposing again before a new lift is rated, changes nothing more."""
    rate(profiles_dir, chest=dict.fromkeys(PHASES, "less"))
    proposal = tuning.propose("demo", profiles_folder=profiles_dir)
    tuning.accept(proposal, by="n", profiles_folder=profiles_dir)
    again = tuning.propose("demo", profiles_folder=profiles_dir)
    assert not again.changed and "not made with the current forces" in again.notes[-1]


@pytest.mark.slow  # over 0.3 s of CPU
def test_a_lowering_rates_the_same_keyframes(profiles_dir: Path) -> None:
    rate(profiles_dir, chest={"C3-C4": "more"}, direction="lower")
    p = tuning.propose("demo", profiles_folder=profiles_dir)
    assert chest(p.after, 3) > chest(p.before, 3) and chest(p.after, 4) > chest(p.before, 4)


@pytest.mark.slow  # over 0.3 s of CPU
def test_a_refused_step_is_halved(profiles_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rate(profiles_dir, chest={"C1-C2": "less"})
    real = tuning._judged
    calls: list[float] = []

    def refuse_full_step(profile, forces, robot, duration_s):
        calls.append(forces[1].chest_n)
        if len(calls) == 1:
            return "pretend the verdict refuses it", None, None
        return real(profile, forces, robot, duration_s)

    monkeypatch.setattr(tuning, "_judged", refuse_full_step)
    p = tuning.propose("demo", profiles_folder=profiles_dir)
    assert p.changed and p.scale == 0.5 and p.verdict.ok
    assert any("would be refused" in n for n in p.notes)


@dataclass(frozen=True)
class Person:
    height_mm: float
    weight_kg: float


wants = st.dictionaries(st.sampled_from(PHASES), st.sampled_from(["less", "more"]), max_size=4)


# Eight people and answer histories (each up to four lifts: about a second of CPU apiece; 12
# before). Sized by bugs put in by hand: a keyframe step bounded at 16.5 % instead of 15 % (in
# the step's solve) fails within three examples in each of 8 seeds, and armpit answers ignored
# (no change where only the armpits were named) within eight in each of 24 seeds (within six in
# 23, within three in 4 of 8).
@pytest.mark.slow
@settings(
    max_examples=8,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    height_mm=st.floats(1650, 1820),
    weight_kg=st.floats(58, 83),
    lifts=st.lists(st.tuples(wants, wants), min_size=1, max_size=4),
)
def test_every_proposal_is_bounded_and_accepted(
    tmp_path_factory: pytest.TempPathFactory,
    height_mm: float,
    weight_kg: float,
    lifts: list[tuple[dict[str, str], dict[str, str]]],
) -> None:
    """For anyone in the training range and any answers, every proposal keeps the bound, the
    range and the ceilings, and the verdict accepts it; accepted, the next lift plans on it."""
    folder = tmp_path_factory.mktemp("profiles")
    save_profile(make_profile("p", height_mm, weight_kg), folder)
    robot = load_robot_config()
    for c, a in lifts:
        rate(folder, "p", chest=c, armpit=a)
        p = tuning.propose("p", profiles_folder=folder)
        model = p.model_forces
        assert p.verdict.ok
        for b, af, m in zip(p.before, p.after, model, strict=True):
            for name in ("chest_n", "armpit_n"):
                step = abs(getattr(af, name) - getattr(b, name)) / getattr(m, name)
                assert step <= tuning.STEP_BOUND + 1e-9
                assert abs(getattr(af, name) / getattr(m, name) - 1) <= 0.5 + 1e-9
            assert (af.foot_x_n, af.foot_y_n) == (b.foot_x_n, b.foot_y_n)
            assert af.chest_n < robot.ceilings.chest_n and af.armpit_n < robot.ceilings.armpit_n
        assert p.changed == (bool(c) or bool(a))
        if p.changed:
            tuning.accept(p, by="n", profiles_folder=folder)
            planned = plan("p", profiles_folder=folder)
            assert planned.source.forces == p.after and planned.verdict.ok


# ---------------------------------------------------------------------------------------------
# The planner's default, and going back.


@pytest.mark.slow  # over 0.3 s of CPU
def test_plans_use_personal_forces_after_accept(profiles_dir: Path) -> None:
    model_plan = plan("demo", profiles_folder=profiles_dir)
    assert model_plan.source.origin.startswith("model:")
    rate(profiles_dir, chest={"C1-C2": "less"})
    entry = tuning.accept(
        tuning.propose("demo", profiles_folder=profiles_dir), by="n", profiles_folder=profiles_dir
    )
    personal = plan("demo", profiles_folder=profiles_dir)
    assert personal.source.origin == f"personal:{entry.seq}"
    assert personal.source.shown == "personal, tuned from 1 rated lift"
    assert personal.source.in_training_range is None and personal.warnings == ()
    assert plan("demo", profiles_folder=profiles_dir, model_forces=True).source.forces == (
        model_plan.source.forces
    )

    @dataclass(frozen=True)
    class Request:
        profile_id: str = "demo"
        profiles_folder: Path | None = profiles_dir
        forces_path: Path | None = None
        model_path: Path | None = None
        robot_config: Path | None = None
        duration_s: float = 26.0
        model_forces: bool = False

    assert plan_request(Request()).source.origin == f"personal:{entry.seq}"
    assert plan_request(Request(model_forces=True)).source.origin.startswith("model:")


# ---------------------------------------------------------------------------------------------
# The CLI.


def test_cli_tune_with_nothing_rated(runner: CliRunner, profiles_dir: Path) -> None:
    result = runner.invoke(app, ["profile", "tune", "demo", "--profiles-dir", str(profiles_dir)])
    assert result.exit_code == 0, result.stderr
    assert "no rated lifts: nothing to tune" in result.stdout
    assert "no change proposed" in result.stdout


@pytest.mark.slow
def test_cli_tune_shows_and_accepts(runner: CliRunner, profiles_dir: Path) -> None:
    rate(profiles_dir, chest={"C1-C2": "less"})
    rate(profiles_dir, chest={"C1-C2": "less"}, armpit={"C3-C4": "more"})
    args = ["profile", "tune", "demo", "--profiles-dir", str(profiles_dir)]
    shown = runner.invoke(app, args, env={"COLUMNS": "160"})
    assert shown.exit_code == 0, shown.stderr
    out = shown.stdout
    assert "tuned on 2 rated lifts" in out and "chest C1-C2: less" in out
    assert "holder moves (mm)" in out and "largest move along the lift" in out
    assert "each % is of the current force; the step bound below is of the model's" in out
    # every phase as felt, the named ones and the ones kept (why a neighbour's keyframe moves)
    assert "felt per phase, % of the model's lift" in out
    assert out.count("(right)") == 6 and "(less)" in out and "(more)" in out
    assert "-0.0%" not in out
    assert f"at most {tuning.STEP_BOUND:.1%}" in out
    assert "verdict: a session would run this lift" in out
    assert "liftcli profile tune demo --accept" in out
    doc = json.loads(runner.invoke(app, [*args, "--json"]).stdout)
    assert doc["changed"] and doc["verdict"]["ok"] and doc["accepted"] is None
    assert doc["ratings_used"] == [1, 2] and len(doc["holder_shift_mm"]) == 5
    accepted = runner.invoke(app, [*args, "--accept", "--by", "nurse-b"])
    assert accepted.exit_code == 0, accepted.stderr
    assert "accepted: entry 3" in accepted.stdout and "nurse-b" in accepted.stdout
    (entry,) = [e for e in ComfortLog(profiles_dir, "demo").entries() if e.kind == "tuning"]
    assert entry.by == "nurse-b" and entry.body.ratings == (1, 2)  # type: ignore[union-attr]
    assert entry.body.started_from.startswith("model:")  # type: ignore[union-attr]
    assert entry.body.forces == tuple(  # type: ignore[union-attr]
        tuning.ComfortForces(d["chest_n"], d["armpit_n"], d["foot_x_n"], d["foot_y_n"])
        for d in doc["after"]
    )
    again = runner.invoke(app, [*args, "--accept"])
    assert again.exit_code == 0 and "nothing to accept" in again.stdout


@pytest.mark.slow
def test_cli_preview_says_personal_and_goes_back(runner: CliRunner, profiles_dir: Path) -> None:
    rate(profiles_dir, chest={"C1-C2": "less"})
    runner.invoke(app, ["profile", "tune", "demo", "--accept", "--profiles-dir", str(profiles_dir)])
    base = ["trajectory", "preview", "demo", "--profiles-dir", str(profiles_dir)]
    wide = {"COLUMNS": "200"}
    personal = runner.invoke(app, base, env=wide)
    assert personal.exit_code == 0, personal.stderr
    assert "forces: personal, tuned from 1 rated lift" in personal.stdout
    model = runner.invoke(app, [*base, "--forces", "model"], env=wide)
    assert model.exit_code == 0, model.stderr
    assert "forces: model:" in model.stdout
    generate = ["trajectory", "generate", "demo", "--profiles-dir", str(profiles_dir)]
    generated = runner.invoke(app, generate)
    assert generated.exit_code == 0, generated.stderr
    doc = json.loads(generated.stdout)
    personal_x = plan("demo", profiles_folder=profiles_dir).trajectory.keyframes[1].x_m
    model_x = (
        plan("demo", profiles_folder=profiles_dir, model_forces=True).trajectory.keyframes[1].x_m
    )
    assert doc["keyframes"][1]["x_m"] == pytest.approx(personal_x) != pytest.approx(model_x)


@pytest.mark.slow
def test_session_records_personal_forces(
    runner: CliRunner, profiles_dir: Path, tmp_path: Path
) -> None:
    from liftcli.recording.metadata import METADATA_START
    from liftcli.recording.reader import open_recording

    rate(profiles_dir, chest={"C1-C2": "less"})
    runner.invoke(app, ["profile", "tune", "demo", "--accept", "--profiles-dir", str(profiles_dir)])
    out = tmp_path / "lift.mcap"
    args = ["session", "run", "demo", "--robot", "mock", "--speed", "max", "--quiet"]
    result = runner.invoke(app, [*args, "--out", str(out), "--profiles-dir", str(profiles_dir)])
    assert result.exit_code == 0, result.stderr
    start = open_recording(out).metadata(METADATA_START)
    assert start["forces_origin"] == "personal:2"


@pytest.mark.parametrize(
    "args",
    [
        ["profile", "tune", "nobody"],
        ["profile", "tune", "../x"],
        ["profile", "tune", "demo", "--robot-config", "/nonexistent.toml"],
    ],
)
def test_cli_tune_bad_input(runner: CliRunner, profiles_dir: Path, args: list[str]) -> None:
    assert_bad_input(runner.invoke(app, [*args, "--profiles-dir", str(profiles_dir)]))


def test_cli_tune_damaged_log(runner: CliRunner, profiles_dir: Path) -> None:
    rate(profiles_dir, chest={"C1-C2": "less"})
    log = profiles_dir / "demo.comfort.jsonl"
    log.write_text(log.read_text().replace("less", "more"))
    result = runner.invoke(app, ["profile", "tune", "demo", "--profiles-dir", str(profiles_dir)])
    assert "line 1" in assert_bad_input(result)
    generate = ["trajectory", "generate", "demo", "--profiles-dir", str(profiles_dir)]
    planned = runner.invoke(app, generate)
    assert_bad_input(planned)  # a damaged log is never passed over for the model
