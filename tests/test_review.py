"""Review metrics on constructed pairs with known answers, and on recorded sessions."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import START_WALL_NS, demo_start_metadata
from hypothesis import given, settings
from hypothesis import strategies as st

from liftcli.errors import InputError
from liftcli.export import CSV_COLUMNS
from liftcli.recording.writer import SessionRecorder
from liftcli.replay.foxglove_view import scene_from_recording
from liftcli.replay.review import (
    common_grid,
    compare_trajectories,
    deviation_percent,
    error_stats,
    review_document,
    review_session,
    time_above_s,
)
from liftcli.series import PHASES, Series, peak, phase_spans_s, phase_stats


def write_csv(
    path: Path, t: np.ndarray, x: np.ndarray, y: np.ndarray, alpha_deg: np.ndarray
) -> Path:
    zeros = np.zeros_like(t)
    table = np.column_stack([t, x, y, alpha_deg, zeros, zeros, zeros])
    np.savetxt(path, table, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.12g")
    return path


# ---------------------------------------------------------------------------------------------
# The metrics themselves.


def test_deviation_is_the_papers_ratio() -> None:
    r = np.array([1.0, 2.0, 3.0, 4.0])
    assert deviation_percent(1.1 * r, r) == pytest.approx(10.0)
    assert deviation_percent(r + 0.5, r) == pytest.approx(100 * 0.5 / 2.5)
    # signs do not cancel: |a - r| per sample
    assert deviation_percent(r + np.array([1, -1, 1, -1]), r) == pytest.approx(100 * 1 / 2.5)
    assert deviation_percent(r, r) == 0.0
    assert deviation_percent(r, np.zeros(4)) is None  # mean |r| = 0: undefined


@pytest.mark.slow
@given(
    st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=50),
    st.floats(0.01, 10.0),
)
@settings(max_examples=100, deadline=None)
def test_deviation_is_scale_free(values: list[float], factor: float) -> None:
    """The same ratio whatever the unit (mm or m, deg or rad)."""
    r = np.array(values)
    a = r + 1.0
    d = deviation_percent(a, r)
    if d is None:  # a reference of zeros, or one whose mean magnitude is not a normal double
        assert np.mean(np.abs(r)) < np.finfo(float).tiny
        return
    assert deviation_percent(a * factor, r * factor) == pytest.approx(d, rel=1e-9)


def _bounds(spans: tuple[tuple[str, float, float], ...]) -> tuple[float, ...]:
    return (*(a for _, a, _ in spans), spans[-1][2])


def test_phases_follow_the_keyframe_times() -> None:
    assert _bounds(phase_spans_s(0.0, 26.0)) == pytest.approx((0, 5, 10, 18, 26))
    assert _bounds(phase_spans_s(2.0, 13.0)) == pytest.approx((2, 4.5, 7, 11, 15))
    assert [name for name, _, _ in phase_spans_s(0.0, 26.0)] == list(PHASES)
    t = np.arange(0, 2601) / 100.0
    # value = the phase number: a step function
    v = np.searchsorted([5.0, 10.0, 18.0], t, side="right").astype(float)
    v[t == 26.0] = 3.0
    s = Series(t, {"chest_n": v, "x_m": -v})
    phases = phase_stats(s, phase_spans_s(0.0, 26.0))
    assert [p.phase for p in phases] == list(PHASES)
    for i, p in enumerate(phases):
        assert p.stats["chest_n"].mean == pytest.approx(i)
        assert p.stats["chest_n"].peak == pytest.approx(i)
        assert p.stats["x_m"].peak == pytest.approx(-i)  # signed: largest magnitude


def test_a_lowerings_phases_run_c3_c4_first_at_its_own_keyframe_times() -> None:
    """A lowering passes keyframe C_i at T - t_i: C4 at 0 s, C3 at 8 s, C2 at 16 s, C1 at 21 s,
    C0 at 26 s. Each phase keeps the name of its two keyframes (a rating's), in time order."""
    spans = phase_spans_s(0.0, 26.0, "lower")
    assert [name for name, _, _ in spans] == ["C3-C4", "C2-C3", "C1-C2", "C0-C1"]
    assert _bounds(spans) == pytest.approx((0, 8, 16, 21, 26))
    t = np.arange(0, 2601) / 100.0
    # the lowering's C3-C4 (0-8 s) reads 3, its C0-C1 (21-26 s) reads 0
    v = 3.0 - np.searchsorted([8.0, 16.0, 21.0], t, side="right").astype(float)
    v[t == 26.0] = 0.0
    by_name = {p.phase: p for p in phase_stats(Series(t, {"chest_n": v}), spans)}
    for i, name in enumerate(PHASES):
        assert by_name[name].stats["chest_n"].mean == pytest.approx(i)
    assert (by_name["C3-C4"].t_start_s, by_name["C3-C4"].t_end_s) == pytest.approx((0, 8))


def test_peak_keeps_its_sign_and_ignores_nan() -> None:
    assert peak(np.array([1.0, -3.0, 2.0])) == -3.0
    assert peak(np.array([np.nan, 2.0])) == 2.0
    assert math.isnan(peak(np.array([np.nan])))


def test_time_above_counts_the_intervals_that_start_above() -> None:
    t = np.arange(0, 11) * 0.1  # 0.0 .. 1.0 s
    v = np.where((t >= 0.3 - 1e-9) & (t < 0.6 - 1e-9), 10.0, 0.0)  # above at 0.3, 0.4, 0.5
    assert time_above_s(t, v, 5.0) == pytest.approx(0.3)
    assert time_above_s(t, v, 10.0) == 0.0  # "above", not "at"
    assert time_above_s(t[:1], v[:1], 5.0) == 0.0


def test_error_stats() -> None:
    e = np.array([3.0, -4.0, 0.0, np.nan])
    s = error_stats(e)
    assert (s.mean_abs, s.max_abs) == pytest.approx((7 / 3, 4.0))
    assert s.rms == pytest.approx(math.sqrt(25 / 3))


def test_common_grid_refuses_another_time_span() -> None:
    a = Series(np.linspace(0, 26, 2601), {"x_m": np.zeros(2601)})
    r = Series(np.linspace(0, 30, 301), {"x_m": np.zeros(301)})
    with pytest.raises(InputError, match="same time span"):
        common_grid(a, r)
    # within half a sample of the coarser grid is the same span
    r2 = Series(np.linspace(0, 26.04, 261), {"x_m": np.zeros(261)})
    grid = common_grid(a, r2)
    assert len(grid) == 261 and grid[-1] == pytest.approx(26.0)


# ---------------------------------------------------------------------------------------------
# review compare A B on CSVs.


def test_compare_constructed_trajectories(tmp_path: Path) -> None:
    """B is the reference. A = 1.1 B in x, B + 20 mm in y, B - 2 deg in alpha, on another
    sample rate: known deviations and differences."""
    tb = np.linspace(0, 26, 2601)
    xb = 0.4 + 0.1 * np.sin(tb / 4)
    yb = 1.0 + 0.2 * tb / 26
    ab = 20 + 5 * np.cos(tb / 5)
    b = write_csv(tmp_path / "b.csv", tb, xb, yb, ab)
    ta = np.linspace(0, 26, 1301)  # 50 Hz: the common grid
    xa = 1.1 * (0.4 + 0.1 * np.sin(ta / 4))
    ya = 1.0 + 0.2 * ta / 26 + 0.02
    aa = 20 + 5 * np.cos(ta / 5) - 2.0
    a = write_csv(tmp_path / "a.csv", ta, xa, ya, aa)
    review = compare_trajectories(a, b)
    assert review.deviations["x"] == pytest.approx(10.0, rel=1e-6)
    yb_on_grid = 1.0 + 0.2 * ta / 26
    assert review.deviations["y"] == pytest.approx(100 * 0.02 / yb_on_grid.mean(), rel=1e-6)
    ab_on_grid = np.interp(ta, tb, ab)
    assert review.deviations["alpha"] == pytest.approx(100 * 2.0 / ab_on_grid.mean(), rel=1e-5)
    assert "chest" not in review.deviations
    assert review.tracking["y_m"].mean_abs == pytest.approx(0.02, abs=1e-9)
    assert review.tracking["alpha_rad"].max_abs == pytest.approx(math.radians(2.0), abs=1e-6)
    doc = review_document(review)
    assert doc["tracking_error"]["y_mm"]["rms"] == pytest.approx(20.0, abs=1e-6)  # type: ignore[index]
    assert doc["reference"]["deviation_percent"]["x"] == pytest.approx(10.0, rel=1e-6)  # type: ignore[index]
    assert [p["phase"] for p in doc["phases"]] == list(PHASES)  # type: ignore[union-attr]
    first = doc["phases"][0]  # type: ignore[index]
    assert first["x_mm"]["peak"] == pytest.approx(1000 * xa[ta < 5].max(), rel=1e-9)


def test_compare_identical_is_zero(tmp_path: Path) -> None:
    t = np.linspace(0, 26, 261)
    p = write_csv(tmp_path / "a.csv", t, 0.4 + 0 * t, 1.0 + t / 100, 20 + 0 * t)
    review = compare_trajectories(p, p)
    assert review.deviations == {"x": 0.0, "y": 0.0, "alpha": 0.0}


def test_compare_refuses_a_reference_on_another_span(tmp_path: Path) -> None:
    a = write_csv(tmp_path / "a.csv", np.linspace(0, 26, 261), *(np.ones((3, 261))))
    b = write_csv(tmp_path / "b.csv", np.linspace(0, 20, 201), *(np.ones((3, 201))))
    with pytest.raises(InputError, match=r"reference b\.csv spans 0-20 s"):
        compare_trajectories(a, b)


def test_compare_refuses_bad_files(tmp_path: Path) -> None:
    good = write_csv(tmp_path / "a.csv", np.linspace(0, 26, 261), *(np.ones((3, 261))))
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x\n0,1\n")
    with pytest.raises(InputError, match="header"):
        compare_trajectories(good, bad)
    with pytest.raises(InputError, match="no such file"):
        compare_trajectories(good, tmp_path / "missing.csv")
    back = write_csv(tmp_path / "back.csv", np.array([0.0, 2.0, 1.0]), *(np.ones((3, 3))))
    with pytest.raises(InputError, match="increase"):
        compare_trajectories(good, back)


# ---------------------------------------------------------------------------------------------
# Sessions: a recording with known values, written by the session recorder.

LIMITS = {"chest_n": 300.0, "armpit_n": 50.0, "tracking_mm": 15.0, "tracking_deg": 2.0}


def record(
    path: Path,
    duration_s: float,
    chest: callable,  # type: ignore[valid-type]
    x_error_m: float = 0.0,
    rate_hz: float = 100.0,
    stop_at_s: float | None = None,
    stopped: bool = False,
) -> Path:
    """A session recording, written by liftcli's recorder, with chosen measured values; with
    ``stopped``, ended by a protective stop at ``stop_at_s``."""
    import json

    rec = SessionRecorder(path, scene=scene_from_recording)
    rec.begin(START_WALL_NS, demo_start_metadata(duration_s, safety_limits=json.dumps(LIMITS)))
    n = round(duration_s * rate_hz) + 1
    for k in range(n):
        t = k / rate_hz
        if stop_at_s is not None and t > stop_at_s:
            break
        tn = round(t * 1e9)
        x, y, a = 0.4 + 0.001 * t, 1.2, 0.45
        sp = SimpleNamespace(t_s=t, x_m=x, y_m=y, alpha_rad=a, vx_m_s=0.001, vy_m_s=0.0,
                             valpha_rad_s=0.0)  # fmt: skip
        stt = SimpleNamespace(t_s=t, seq=k, x_m=x + x_error_m, y_m=y, alpha_rad=a, vx_m_s=0.0,
                              vy_m_s=0.0, valpha_rad_s=0.0, chest_n=chest(t), armpit_n=10.0,
                              foot_x_n=5.0, foot_y_n=90.0, flags=0)  # fmt: skip
        rec.state(tn, stt, True)
        rec.setpoint(tn, sp, 0.0, 250.0)
        rec.maybe_flush(tn)
    rec.event(0, "info", "start")
    if stop_at_s is not None and stopped:
        rec.finish(
            {"outcome": "protective-stop", "reason": "chest force", "stopped_at_s": str(stop_at_s)}
        )
    else:
        rec.finish({"outcome": "completed", "reason": "lift complete"})
    return path


@pytest.mark.slow
def test_session_review_known_values(tmp_path: Path) -> None:
    # chest 320 N (above the 300 N limit) from 5 s to 7 s, 250 N otherwise; x off by 5 mm
    path = record(
        tmp_path / "s.mcap", 26.0, lambda t: 320.0 if 5.0 <= t < 7.0 - 1e-9 else 250.0, 0.005
    )
    r = review_session(path)
    assert r.kind == "session" and r.duration_s == 26.0
    above = {a.quantity: a.seconds for a in r.time_above}
    assert above["chest_n"] == pytest.approx(2.0, abs=1e-6)
    assert above["armpit_n"] == 0.0
    assert above["tracking_x_m"] == 0.0  # 5 mm < 15 mm
    assert r.tracking["x_m"].mean_abs == pytest.approx(0.005, abs=1e-9)
    assert r.tracking["y_m"].max_abs == pytest.approx(0.0, abs=1e-12)
    c1 = r.phases[1].stats["chest_n"]  # C1-C2: 5-10 s, 2 s of 320 N in 5 s
    assert c1.peak == 320.0
    assert c1.mean == pytest.approx((200 * 320 + 300 * 250) / 500)
    assert r.phases[0].stats["chest_n"].mean == pytest.approx(250.0)
    doc = review_document(r)
    assert doc["time_above_limit_s"]["tracking_x_mm"]["limit"] == pytest.approx(15.0)  # type: ignore[index]


@pytest.mark.slow
def test_session_against_session_and_csv(tmp_path: Path) -> None:
    a = record(tmp_path / "a.mcap", 26.0, lambda t: 275.0, 0.0)
    b = record(tmp_path / "b.mcap", 26.0, lambda t: 250.0, 0.0)
    r = review_session(a, b)
    assert r.deviations["chest"] == pytest.approx(10.0)
    assert r.deviations["x"] == pytest.approx(0.0, abs=1e-9)
    t = np.linspace(0, 26, 261)
    csv = write_csv(tmp_path / "ref.csv", t, 0.4 + 0.001 * t, 1.2 + 0 * t, np.degrees(0.45) + 0 * t)
    r2 = review_session(a, csv)
    assert r2.deviations["chest"] is None
    assert r2.deviations["x"] == pytest.approx(0.0, abs=1e-6)
    assert any("no chest force" in n for n in r2.notes)


@pytest.mark.slow
def test_a_review_against_a_reference_keeps_the_sessions_direction(tmp_path: Path) -> None:
    """The reviewed session's direction survives a --reference (it was dropped: None)."""
    a = record(tmp_path / "a.mcap", 26.0, lambda t: 275.0)
    b = record(tmp_path / "b.mcap", 26.0, lambda t: 250.0)
    alone, compared = review_session(a), review_session(a, b)
    assert alone.direction == "lift"
    assert compared.direction == alone.direction
    assert review_document(compared)["direction"] == "lift"
    assert compared.notes[: len(alone.notes)] == alone.notes


@pytest.mark.slow
def test_session_reference_on_another_span_is_refused(tmp_path: Path) -> None:
    a = record(tmp_path / "a.mcap", 26.0, lambda t: 250.0)
    short = record(tmp_path / "short.mcap", 26.0, lambda t: 250.0, stop_at_s=12.0)
    with pytest.raises(InputError, match="same time span"):
        review_session(a, short)
    other = record(tmp_path / "other.mcap", 20.0, lambda t: 250.0)
    with pytest.raises(InputError, match="same time span"):
        review_session(a, other)


def test_stopped_session_reviews_the_phases_it_reached(tmp_path: Path) -> None:
    path = record(tmp_path / "s.mcap", 26.0, lambda t: 250.0, stop_at_s=7.0)
    r = review_session(path)
    assert r.phases[0].stats["chest_n"].mean == pytest.approx(250.0)
    assert math.isnan(r.phases[3].stats["chest_n"].mean)
    doc = review_document(r)
    assert doc["phases"][3]["chest_n"] == {"peak": None, "mean": None}  # type: ignore[index]


def test_the_phase_a_stop_cut_short_says_so_in_its_heading(tmp_path: Path) -> None:
    """A stop at 7 s, in C1-C2 (5-10 s): its column's figures cover 5-7 s, and its heading
    says so; the phases before and after it keep their plain headings."""
    from typer.testing import CliRunner

    from liftcli.cli.app import app

    path = record(tmp_path / "s.mcap", 26.0, lambda t: 250.0, stop_at_s=7.0, stopped=True)
    result = CliRunner().invoke(app, ["review", str(path), "--profiles-dir", str(tmp_path)])
    assert result.exit_code == 0, result.stderr
    words = " ".join(result.stdout.split())
    assert "C1-C2 (5-10 s, to the stop at 7.00 s)" in words, result.stdout
    assert "C0-C1 (0-5 s)" in words and "C2-C3 (10-18 s)" in words


def test_a_reference_below_the_smallest_normal_double_has_no_deviation() -> None:
    # found by hypothesis: mean |r| of [0, 5e-324] rounds to 0, and of [5e-324, 5e-324] the
    # ratio is infinite
    assert deviation_percent(np.array([1.0, 1.0]), np.array([0.0, 5e-324])) is None
    assert deviation_percent(np.array([1.0, 1.0]), np.array([5e-324, 5e-324])) is None
