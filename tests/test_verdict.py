"""The plan's verdict (liftcli.verdict): everyone in range is lifted, and the envelope, the plan
and a real mock session agree on who is.

The sweeps here are coarse (CI); ``benchmarks/bench_sweep.py`` runs the fine grid. Each real
session runs once per module (``sessions``): the grid's corners are sample cells too.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import BUNDLED_PROFILES, EXAMPLES, assert_bad_input, subject_forces, subject_profile
from typer.testing import CliRunner

from liftcli.cli.app import app
from liftcli.cli.flags import flag
from liftcli.errors import Remedy
from liftcli.forces.envelope import compute_envelope
from liftcli.forces.model import load_model, predict
from liftcli.mechanics.trajectory import build_trajectory
from liftcli.numbers import distinct
from liftcli.profiles import make_profile, save_profile
from liftcli.robotconfig import load_robot_config
from liftcli.verdict import FORECAST_FORCE_FRACTION, ProblemKind, judge

# its module fixture is costly: one worker computes it once
pytestmark = pytest.mark.xdist_group("verdict")

ROBOT = load_robot_config()
MODEL = load_model()
(H_LO, H_HI), (W_LO, W_HI) = MODEL.cohort.height_range_mm, MODEL.cohort.weight_range_kg


def _session(tmp_path: Path, height_mm: float, weight_kg: float, *extra: str) -> tuple[int, str]:
    """``session run`` for a new profile on the model's forces, no flag: (exit code, stderr)."""
    pid = f"p{height_mm:.0f}-{weight_kg:.1f}".replace(".", "_")
    folder = tmp_path / "profiles"
    folder.mkdir(exist_ok=True)
    save_profile(make_profile(pid, height_mm, weight_kg), folder)
    out = str(tmp_path / f"{pid}.mcap")
    args = ["session", "run", pid, "--robot", "mock", "--speed", "max", "--quiet",
            "--profiles-dir", str(folder), "--out", out, *extra]  # fmt: skip
    result = CliRunner().invoke(app, args)
    return result.exit_code, result.stderr


Session = Callable[[float, float], tuple[int, str]]


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Session:
    """:func:`_session` with no flag, run once per person for the whole module (a real session
    is about a second of CPU; the same person gives the same answer)."""
    folder = tmp_path_factory.mktemp("sessions")
    done: dict[tuple[float, float], tuple[int, str]] = {}

    def run(height_mm: float, weight_kg: float) -> tuple[int, str]:
        key = (float(height_mm), float(weight_kg))
        if key not in done:
            done[key] = _session(folder, *key)
        return done[key]

    return run


# -- everyone in range ------------------------------------------------------------------------


def _coarse_grid() -> list[tuple[float, float]]:
    """3 x 3 over the training range: its four corners, the middles of its four edges and its
    centre (16 people, 4 x 4, before). Over the 100 x 100 envelope the hardest lifts lie here:
    the smallest knee margin (1820 mm, 83 kg), the largest chest forecast (1650 mm, 58 kg) and
    the longest shortest lift (1820 mm, 58 kg) are corners, and the largest armpit forecast
    (1758 mm, 83 kg) is within 0.01 % of the heavy edge's middle (1735 mm, 83 kg)."""
    return [
        (float(h), float(round(w, 1)))
        for h in np.linspace(H_LO, H_HI, 3)
        for w in np.linspace(W_LO, W_HI, 3)
    ]


@pytest.mark.slow
def test_everyone_on_a_coarse_grid_over_the_training_range_is_lifted(sessions: Session) -> None:
    """A new profile, the model's own forces, the default 26 s and robot, no override: every
    one of 9 people spanning the training range (its corners, the middles of its edges and its
    centre) completes, exit 0, and no warning reaches stderr."""
    grid = _coarse_grid()
    heights, weights = {h for h, _ in grid}, {w for _, w in grid}
    assert (min(heights), max(heights), min(weights), max(weights)) == (H_LO, H_HI, W_LO, W_HI)
    assert len(grid) == 9
    failed = []
    for h, w in grid:
        code, stderr = sessions(h, w)
        if code != 0 or stderr:
            failed.append((h, w, code, stderr.strip()[-200:]))
    assert not failed, failed


@pytest.mark.slow
def test_the_envelope_says_every_in_range_person_is_served_with_margin() -> None:
    """The 10,000-person envelope over the training range: every cell ok, and the forecast
    forces stay below the monitor's warning fraction of the default limits."""
    h, w = np.meshgrid(np.linspace(H_LO, H_HI, 100), np.linspace(W_LO, W_HI, 100))
    env = compute_envelope(MODEL, ROBOT, h.ravel() / 1000, w.ravel())
    assert env.ok.all()
    assert env.in_training_range.all()
    assert float(np.max(env.peak_chest_n / env.chest_limit_n)) < FORECAST_FORCE_FRACTION
    assert float(np.max(env.peak_armpit_n / env.armpit_limit_n)) < FORECAST_FORCE_FRACTION


# Cells chosen to include every kind of verdict: in range (ok: the centre and two corners of the
# training range, all three on the coarse grid too), light and short (implausible postures on
# extrapolated forces), tall and heavy (beyond the y range or speed limits).
SAMPLE_CELLS = [(1735, 70.5), (1650, 83.0), (1820, 58.0), (1500, 45.0), (1450, 110.0),
                (1950, 110.0), (1950, 40.0), (1600, 50.0)]  # fmt: skip
# The two corners are left to the coarse grid's sessions (exit 0) and the 10,000-person envelope
# (ok): together they say the same of them, and a worker of its own (pytest -n) would run both
# sessions again.
SESSION_CELLS = [c for c in SAMPLE_CELLS if c not in ((1650, 83.0), (1820, 58.0))]


@pytest.mark.slow
def test_envelope_ok_equals_a_real_mock_session(sessions: Session) -> None:
    """``envelope``'s ok means "a session would complete": on sample cells inside (the centre)
    and outside the range, ok is exactly exit 0 of a real mock session; not ok is a refusal
    (exit 2) or a protective stop (exit 3)."""
    h = np.array([c[0] for c in SESSION_CELLS]) / 1000
    w = np.array([c[1] for c in SESSION_CELLS])
    env = compute_envelope(MODEL, ROBOT, h, w)
    assert env.ok.any() and not env.ok.all()  # the sample holds both answers
    for i, (hh, ww) in enumerate(SESSION_CELLS):
        code, stderr = sessions(hh, ww)
        assert (code == 0) == bool(env.ok[i]), (hh, ww, code, stderr, env.problems(i))
        assert code in (0, 2, 3)


# -- one verdict, wherever it is shown ------------------------------------------------------


def test_plan_verdict_equals_the_envelope_cell() -> None:
    for hh, ww in SAMPLE_CELLS:
        profile = make_profile("x", hh, ww)
        traj = build_trajectory(profile, predict(MODEL, profile.height_m, ww).forces, ROBOT)
        env = compute_envelope(MODEL, ROBOT, np.array([profile.height_m]), np.array([ww]))
        assert judge(traj, ROBOT).ok == bool(env.ok[0]), (hh, ww)


@pytest.mark.slow
def test_generate_and_preview_report_a_refusing_verdict(tmp_path: Path) -> None:
    """Subject 3's Table 5 lift is plausible at every keyframe but brings the knee within the
    margin of straight: generate and preview exit 0 and say plainly that a session would
    refuse it; the session does refuse it, with the same reason."""
    forces = str(EXAMPLES / "forces" / "subject3.csv")
    common = ["subject3", "--forces", forces, "--profiles-dir", str(BUNDLED_PROFILES)]
    runner = CliRunner()
    gen = runner.invoke(app, ["trajectory", "generate", *common, "--out", str(tmp_path / "a.json")])
    assert gen.exit_code == 0
    assert "a session would refuse this lift: " in gen.stderr
    assert "knee would straighten" in gen.stderr
    prev = runner.invoke(app, ["trajectory", "preview", *common])
    assert prev.exit_code == 0
    assert "verdict: a session would refuse this lift" in " ".join(prev.stdout.split())
    run = runner.invoke(app, ["session", "run", *common, "--robot", "mock", "--speed", "max",
                              "--out", str(tmp_path / "s.mcap")])  # fmt: skip
    line = assert_bad_input(run)
    assert "knee would straighten" in line
    assert not (tmp_path / "s.mcap").exists()


def test_generate_json_carries_the_verdict(tmp_path: Path) -> None:
    import json

    result = CliRunner().invoke(
        app, ["trajectory", "generate", "demo", "--json", "--profiles-dir", str(BUNDLED_PROFILES)]
    )
    assert result.exit_code == 0
    assert result.stderr == ""  # conditioning figures stay in the JSON
    doc = json.loads(result.stdout)
    assert doc["verdict"]["ok"] is True
    assert doc["verdict"]["problems"] == []
    assert 0 < doc["verdict"]["forecast_peak_chest_n"] < doc["verdict"]["chest_limit_n"]
    assert doc["verdict"]["shortest_duration_s"] < 26.0


def test_the_paper_subjects_1_and_2_are_lifted_on_their_table5_forces() -> None:
    for subject in (1, 2):
        traj = build_trajectory(subject_profile(subject), subject_forces(subject), ROBOT)
        verdict = judge(traj, ROBOT)
        assert verdict.ok, verdict.refusal()


# -- refusals a technician can act on -------------------------------------------------------


def test_a_too_short_lift_names_the_shortest_duration_that_fits() -> None:
    profile = make_profile("x", 1740, 70)
    forces = predict(MODEL, profile.height_m, 70.0).forces
    verdict = judge(build_trajectory(profile, forces, ROBOT, 8.0), ROBOT)
    limits = [p for p in verdict.problems if p.kind is ProblemKind.LIMITS]
    assert limits and "lengthen the lift to at least" in limits[0].advice
    shortest = verdict.shortest_duration_s
    assert 8.0 < shortest < 26.0
    # The core names the setting by its parameter (which value fits); the CLI spells the flag.
    (remedy,) = [p for p in limits[0].advice_parts if isinstance(p, Remedy)]
    assert remedy.option == "duration_s" and remedy.value == shortest
    assert "--" not in limits[0].advice
    assert f"(--duration {shortest:g})" in limits[0].line(flag)
    # The named duration fits, and a tenth of a second less does not.
    assert judge(build_trajectory(profile, forces, ROBOT, shortest), ROBOT).ok
    shorter = judge(build_trajectory(profile, forces, ROBOT, shortest - 0.1), ROBOT)
    assert any(p.kind is ProblemKind.LIMITS for p in shorter.problems)


def test_session_with_a_too_short_duration_says_what_to_do(tmp_path: Path) -> None:
    code, stderr = _session(tmp_path, 1740, 70, "--duration", "8")
    assert code == 2
    assert "lengthen the lift to at least" in stderr and "--duration " in stderr
    assert len(stderr.splitlines()) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "arm"], "'arm' is not one of 'mock', 'link'"),
        (["--robot", "link"], "--robot link needs --port"),
        (["--robot", "mock", "--port", "socket://127.0.0.1:1"], "takes no --port"),
    ],
)
def test_robot_arguments_are_checked_before_any_planning(
    args: list[str], message: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import liftcli.pipeline as pipeline

    def no_planning(*a: object, **k: object) -> None:
        raise AssertionError("planned before the robot arguments were checked")

    monkeypatch.setattr(pipeline, "plan", no_planning)
    result = CliRunner().invoke(
        app,
        ["session", "run", "nobody", *args, "--profiles-dir", str(tmp_path)],
    )
    line = assert_bad_input(result)
    assert message in line


@pytest.mark.parametrize(
    ("value", "limit", "decimals"),
    [(49.4, 49.0, 0), (150.7, 150.0, 0), (0.30001, 0.3, 1), (22.04, 22.0, 1), (5.0, 5.0, 0)],
)
def test_compared_numbers_never_print_the_same(value: float, limit: float, decimals: int) -> None:
    a, b = distinct(value, limit, decimals)
    assert (a == b) == (value == limit)
    assert abs(float(a) - value) <= 0.5 * 10.0**-decimals + 1e-12
