"""``liftcli trajectory generate`` and ``preview``: happy paths, and every bad input in one table.

A bad input exits 2 with exactly one stderr line starting ``liftcli: error:``, no traceback,
and neither writes the ``--out`` file nor touches one that exists.
"""

from __future__ import annotations

import json
import stat
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import EXAMPLES, REPO, assert_bad_input, snapshot
from typer.testing import CliRunner

from liftcli import export
from liftcli.cli.app import app
from liftcli.mechanics.body import Body

GOLDEN_CSV = Path(__file__).resolve().parent / "golden" / "subject3_trajectory.csv"
GOLDEN_JSON = GOLDEN_CSV.with_suffix(".json")
SUBJECT3_FORCES = EXAMPLES / "forces" / "subject3.csv"
HEADER = "posture,chest_n,armpit_n,foot_x_n,foot_y_n"
ROWS = SUBJECT3_FORCES.read_text(encoding="utf-8").splitlines()[1:]
# Subject 3's lift on Table 5's forces: the knee straightens to 3.7 deg of flexion at C1, the
# hip 0.5 mm inside the legs' full reach, within the verdict's 3 mm (9.5 deg for Subject 3), so a
# session would refuse it and generate says so on stderr.
REFUSAL = (
    "liftcli: warning: a session would refuse this lift: at t = 5.00 s the knee would "
    "straighten to 3.7 deg of flexion, the hip only 0.5 mm inside the legs' full reach (a plan "
    "needs 3 mm, 9.5 deg of flexion for this person), where a few millimetres of tracking lift "
    "the feet off the pedal; these measured forces do not make a lift the robot "
    "can run for this person: measure them again, or check the profile's height and weight"
)


def _generate(profiles_dir: Path, *args: str) -> list[str]:
    return [
        "trajectory", "generate", "subject3", "--forces", str(SUBJECT3_FORCES),
        "--profiles-dir", str(profiles_dir), *args,
    ]  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Happy paths.


def test_generate_csv_is_the_golden_file(
    runner: CliRunner, profiles_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "lift.csv"
    result = runner.invoke(app, _generate(profiles_dir, "--rate", "10", "--out", str(out)))
    assert result.exit_code == 0, result.stderr
    assert result.stdout.strip() == f"wrote {out} (261 samples, 26 s)"
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    got = export.read_trajectory_csv(out)
    want = export.read_trajectory_csv(GOLDEN_CSV)
    for name in export.CSV_COLUMNS:
        np.testing.assert_allclose(got[name], want[name], rtol=1e-8, atol=1e-12)
    # Subject 3's hip comes within 3 mm of the legs' reach at C1: a session would refuse the lift.
    # That verdict is the one warning line, and the file is still written.
    assert result.stderr.splitlines() == [REFUSAL]


def _assert_close(got: object, want: object, where: str = "$") -> None:
    if isinstance(want, dict):
        assert isinstance(got, dict) and list(got) == list(want), where
        for key in want:
            _assert_close(got[key], want[key], f"{where}.{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_close(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert isinstance(got, int | float), where
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12), where
    else:
        assert got == want, where


def test_generate_json_is_the_golden_document(
    runner: CliRunner, profiles_dir: Path, tmp_path: Path
) -> None:
    """What generate writes is the document tests/test_export.py pins, verdict included."""
    out = tmp_path / "lift.json"
    result = runner.invoke(app, _generate(profiles_dir, "--rate", "10", "--out", str(out)))
    assert result.exit_code == 0, result.stderr
    got = json.loads(out.read_text(encoding="utf-8"))
    want = json.loads(GOLDEN_JSON.read_text(encoding="utf-8"))
    got["liftcli_version"] = want["liftcli_version"]
    _assert_close(got, want)


def test_generate_json_to_file_and_stdout(
    runner: CliRunner, profiles_dir: Path, tmp_path: Path
) -> None:
    out = tmp_path / "lift.json"
    result = runner.invoke(app, _generate(profiles_dir, "--out", str(out)))
    assert result.exit_code == 0, result.stderr
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert len(doc["samples"]["t_s"]) == 2601  # 100 Hz default
    assert [k["t_s"] for k in doc["keyframes"]] == [0.0, 5.0, 10.0, 18.0, 26.0]
    assert doc["verdict"]["ok"] is False
    assert [p["kind"] for p in doc["verdict"]["problems"]] == ["legs"]
    assert REFUSAL.endswith(doc["verdict"]["summary"])
    # Not a terminal (the runner's stdout is a pipe): the JSON, with or without --json.
    for extra in ([], ["--json"]):
        printed = runner.invoke(app, _generate(profiles_dir, *extra))
        assert printed.exit_code == 0, printed.stderr
        assert json.loads(printed.stdout) == doc  # stdout holds the JSON and nothing else
        assert "liftcli: warning" not in printed.stdout
        assert printed.stderr.splitlines() == [REFUSAL]


def test_generate_keeps_conditioning_off_stderr(
    runner: CliRunner, profiles_dir: Path, tmp_path: Path
) -> None:
    """A poorly determined keyframe is a warning entry in the JSON, not a line on stderr."""
    body = Body(1.610, 45.3)
    threshold_n = (
        body.foot_weight_n
        + body.calf_weight_n
        + body.thigh_com_from_hip_m / body.thigh_length_m * body.thigh_weight_n
    )
    posture3 = ROWS[3].split(",")
    # Just below the threshold G0 + G1 + (l22 / l2) G2 the thigh's balance nearly cancels at C3:
    # the knee still flexes, but a 1 % change of the force swings the thigh.
    posture3[4] = f"{threshold_n * 0.99:.4f}"
    forces = tmp_path / "ill.csv"
    forces.write_text("\n".join([HEADER, *ROWS[:3], ",".join(posture3), ROWS[4]]) + "\n")
    args = ["trajectory", "generate", "subject3", "--forces", str(forces)]
    result = runner.invoke(app, [*args, "--profiles-dir", str(profiles_dir)])
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert [(w["kind"], w["posture"]) for w in doc["warnings"]] == [("ill-conditioned", 3)]
    assert "poorly determined" in doc["warnings"][0]["message"]
    assert "poorly determined" not in result.stderr and "posture 3" not in result.stderr
    assert result.stderr.splitlines() == [f"liftcli: warning: {doc['verdict']['summary']}"]


def test_generate_a_lift_a_session_would_run_is_silent(
    runner: CliRunner, profiles_dir: Path
) -> None:
    """The bundled demo on the model's own forces: inside the training range, a verdict a
    session would run, and nothing on stderr."""
    result = runner.invoke(
        app, ["trajectory", "generate", "demo", "--json", "--profiles-dir", str(profiles_dir)]
    )
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    doc = json.loads(result.stdout)
    assert doc["profile"]["height_mm"] == 1740 and doc["profile"]["weight_kg"] == 70.0
    assert doc["in_training_range"] is True
    assert doc["verdict"]["ok"] is True and doc["verdict"]["problems"] == []
    assert doc["verdict"]["summary"] == "a session would run this lift"
    assert doc["verdict"]["forecast_min_knee_flexion_deg"] > 5.0
    assert doc["verdict"]["forecast_min_leg_reach_margin_mm"] > 3.0
    assert doc["verdict"]["shortest_duration_s"] <= 26.0


def _on_a_terminal(*args: str) -> tuple[int, str, str]:
    """Run liftcli with stdout on a pseudo-terminal; (exit code, stdout, stderr)."""
    import os
    import pty

    primary, secondary = pty.openpty()
    env = {k: v for k, v in os.environ.items() if k != "LIFTCLI_PROFILES"}
    env.update(NO_COLOR="1", TERM="dumb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "liftcli", *args],
        stdout=secondary, stderr=subprocess.PIPE, env=env, cwd=REPO,
    )  # fmt: skip
    os.close(secondary)
    chunks = []
    while True:
        try:
            chunk = os.read(primary, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(primary)
    assert proc.stderr is not None
    err = proc.stderr.read().decode()
    proc.stderr.close()
    rc = proc.wait(timeout=60)
    return rc, b"".join(chunks).decode().replace("\r\n", "\n"), err


@pytest.mark.subprocess
def test_generate_on_a_terminal_prints_a_summary_unless_json(profiles_dir: Path) -> None:
    args = [*_generate(profiles_dir)[:5], "--profiles-dir", str(profiles_dir)]
    rc, out, err = _on_a_terminal(*args)
    assert rc == 0, err
    assert not out.lstrip().startswith("{")
    for text in ("C0", "C4", "2601 samples at 100 Hz over 26 s", "verdict: a session would",
                 "--out FILE.json", "--json"):  # fmt: skip
        assert text in out, out
    assert err.splitlines() == [REFUSAL]
    rc, out, err = _on_a_terminal(*args, "--json")
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["format"] == "liftcli-trajectory" and len(doc["samples"]["t_s"]) == 2601
    assert err.splitlines() == [REFUSAL]


def test_generate_duration_and_rate(runner: CliRunner, profiles_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "slow.json"
    result = runner.invoke(
        app, _generate(profiles_dir, "--duration", "52", "--rate", "20", "--out", str(out))
    )
    assert result.exit_code == 0, result.stderr
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["duration_s"] == 52.0 and doc["rate_hz"] == 20.0
    assert [k["t_s"] for k in doc["keyframes"]] == [0.0, 10.0, 20.0, 36.0, 52.0]
    assert len(doc["samples"]["t_s"]) == 52 * 20 + 1


def test_generate_with_robot_config(runner: CliRunner, profiles_dir: Path, tmp_path: Path) -> None:
    config = tmp_path / "robot.toml"
    config.write_text('name = "test rig"\n[ankle]\nx_m = 0.70\n', encoding="utf-8")
    out = tmp_path / "lift.json"
    result = runner.invoke(
        app, _generate(profiles_dir, "--robot-config", str(config), "--out", str(out))
    )
    assert result.exit_code == 0, result.stderr
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["robot"]["name"] == "test rig"
    assert doc["robot"]["ankle"]["x_m"] == 0.70


def test_preview(runner: CliRunner, profiles_dir: Path) -> None:
    result = runner.invoke(
        app,
        [
            "trajectory", "preview", "subject3", "--forces", str(SUBJECT3_FORCES),
            "--profiles-dir", str(profiles_dir), "--width", "80", "--height", "30",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    for posture in ("C0", "C1", "C2", "C3", "C4"):
        assert posture in result.stdout
    assert "subject3: 1610 mm, 45.3 kg, 26 s lift" in result.stdout
    assert "x (mm)" in result.stdout and "α (deg)" in result.stdout
    # each quantity above its own plot, the time axis named once, under the last
    lines = result.stdout.splitlines()
    titles = [i for i, line in enumerate(lines) if line.strip() in ("x (mm)", "y (mm)", "α (deg)")]
    assert len(titles) == 3 and all("┌" in lines[i + 1] for i in titles), result.stdout
    words = " ".join(result.stdout.split())
    assert "x raw" in words and "λ, μ: the paper's compensation coefficients" in words
    assert "…" not in result.stdout  # at 80 columns no header or number is cut
    assert len(result.stdout.splitlines()) > 30  # the table and three plots
    assert "verdict: a session would refuse this lift: at t = 5.00 s" in result.stdout
    assert result.stderr.splitlines() == [REFUSAL]


def test_the_previews_plots_are_labelled_at_the_datas_ends(
    runner: CliRunner, profiles_dir: Path
) -> None:
    """A plot a few rows high was labelled at its rows' values: x's lowest label read 414 mm
    where the lift ends at 347 mm (1820 mm, 58 kg)."""
    from liftcli.cli.trajectory import render_plot
    from liftcli.pipeline import plan

    demo = plan("demo", profiles_folder=profiles_dir)
    text = render_plot(demo, 80, 20)
    x_mm = demo.samples.position[:, 0] * 1000
    alpha = np.degrees(demo.samples.position[:, 2])
    labels = [line.split("┤")[0].strip() for line in text.splitlines() if "┤" in line]
    assert f"{x_mm.max():.0f}" in labels and f"{x_mm.min():.0f}" in labels, labels
    assert f"{alpha.max():.1f}" in labels and f"{alpha.min():.1f}" in labels, labels


def test_a_lowerings_preview_is_titled_a_lowering(runner: CliRunner, profiles_dir: Path) -> None:
    result = runner.invoke(
        app,
        [
            "trajectory", "preview", "subject3", "--forces", str(SUBJECT3_FORCES), "--lower",
            "--profiles-dir", str(profiles_dir), "--width", "80", "--height", "30",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert "subject3: 1610 mm, 45.3 kg, 26 s lowering" in result.stdout
    assert "26 s lift" not in result.stdout


@pytest.mark.subprocess
def test_generate_imports_neither_torch_nor_scipy(tmp_path: Path, profiles_dir: Path) -> None:
    driver = (
        "import sys\n"
        "from liftcli.cli import main\n"
        f"rc = main({_generate(profiles_dir, '--out', str(tmp_path / 'x.csv'))!r})\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'scipy'))\n"
        "print(rc, heavy)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", driver], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.stdout.strip().splitlines()[-1] == "0 []", done.stdout + done.stderr
    assert (tmp_path / "x.csv").is_file()


# ---------------------------------------------------------------------------------------------
# Bad input, one table.

Setup = Callable[[Path], None]


def _file(name: str, text: str) -> Setup:
    def setup(folder: Path) -> None:
        (folder / name).write_text(text, encoding="utf-8")

    return setup


def _forces(rows: list[str], header: str = HEADER) -> Setup:
    return _file("forces.csv", "\n".join([header, *rows]) + "\n")


def _profile(name: str, text: str) -> Setup:
    def setup(folder: Path) -> None:
        (folder / "profiles" / name).write_text(text, encoding="utf-8")

    return setup


def _none(folder: Path) -> None:
    pass


# Each case: (set-up in the work folder, the arguments, a phrase the message must contain).
# {w} is the work folder (it holds profiles/, forces.csv, robot.toml); --profiles-dir {w}/profiles
# is added to every command. {forces} is forces.csv if the set-up wrote one, else Subject 3's.
GEN = ["trajectory", "generate"]
PREVIEW = ["trajectory", "preview"]
F = ["--forces", "{forces}"]
R = ["--robot-config", "{w}/robot.toml"]
BAD_INPUTS: dict[str, tuple[Setup, list[str], str]] = {
    "missing profile": (_none, [*GEN, "nobody", *F], "profile 'nobody' not found"),
    "bad profile id": (_none, [*GEN, "no/such", *F], "profile id 'no/such' is not valid"),
    "malformed profile": (_profile("broken.toml", "id = [\n"), [*GEN, "broken", *F],
                          "not valid TOML"),
    "profile height out of range": (
        _profile("tall.toml", 'id = "tall"\nheight_mm = 2500\nweight_kg = 70\n'),
        [*GEN, "tall", *F], "height_mm 2500 mm is outside the accepted range 1200-2100 mm"),
    "profile weight out of range": (
        _profile("light.toml", 'id = "light"\nheight_mm = 1700\nweight_kg = 12\n'),
        [*GEN, "light", *F], "weight_kg 12 kg is outside the accepted range 30-150 kg"),
    "forces file missing": (_none, [*GEN, "demo", "--forces", "{w}/none.csv"], "no such file"),
    "forces wrong header": (_forces(ROWS, "posture,chest,armpit,fx,fy"), [*GEN, "demo", *F],
                            "header must be posture,chest_n,armpit_n,foot_x_n,foot_y_n"),
    "forces four rows": (_forces(ROWS[:4]), [*GEN, "demo", *F], "needs 5 rows"),
    "forces six rows": (_forces([*ROWS, ROWS[0]]), [*GEN, "demo", *F], "needs 5 rows"),
    "forces duplicate posture": (_forces([*ROWS[:4], ROWS[0]]), [*GEN, "demo", *F],
                                 "line 6: posture 0 appears twice"),
    "forces non-numeric": (_forces([ROWS[0], "1,lots,15.06,2.05,78.87", *ROWS[2:]]),
                           [*GEN, "demo", *F], "line 3: chest_n 'lots' is not a number"),
    "forces nan": (_forces([*ROWS[:2], "2,269.50,nan,2.97,76.99", *ROWS[3:]]),
                   [*GEN, "demo", *F], "line 4: armpit_n is nan"),
    "forces negative": (_forces([*ROWS[:3], "3,252.63,14.25,-5.44,102.50", ROWS[4]]),
                        [*GEN, "demo", *F], "line 5: foot_x_n -5.44 N is negative"),
    "forces infeasible": (_forces([*ROWS[:4], "4,20.0,16.24,30.0,100.03"]), [*GEN, "demo", *F],
                          "posture 4: horizontal foot force 30 N is larger than the chest"),
    "forces zero chest": (_forces(["0,0,20.79,5.69,89.09", *ROWS[1:]]), [*GEN, "demo", *F],
                          "posture 0: chest force 0 N must be positive"),
    "out suffix": (_none, [*GEN, "demo", *F, "--out", "{w}/lift.txt"], "use a .json or .csv"),
    "out no suffix": (_none, [*GEN, "demo", *F, "--out", "{w}/lift"], "use a .json or .csv"),
    "duration too short": (_none, [*GEN, "demo", *F, "--duration", "1"],
                           "duration 1.0 s is outside the accepted range 5-600 s"),
    "duration too long": (_none, [*GEN, "demo", *F, "--duration", "601"], "duration 601.0 s"),
    "duration nan": (_none, [*GEN, "demo", *F, "--duration", "nan"], "duration nan s"),
    "duration negative": (_none, [*GEN, "demo", *F, "--duration=-26"], "duration -26.0 s"),
    "duration text": (_none, [*GEN, "demo", *F, "--duration", "long"], "--duration"),
    "rate zero": (_none, [*GEN, "demo", *F, "--rate", "0"],
                  "rate 0.0 Hz is outside the accepted range 1-1000 Hz"),
    "rate too high": (_none, [*GEN, "demo", *F, "--rate", "5000"], "rate 5000.0 Hz"),
    "rate inf": (_none, [*GEN, "demo", *F, "--rate", "inf"], "rate inf Hz"),
    "rate text": (_none, [*GEN, "demo", *F, "--rate", "fast"], "--rate"),
    "unknown option": (_none, [*GEN, "demo", *F, "--speed", "2"], "No such option: --speed"),
    "missing id": (_none, [*GEN, *F], "Missing argument 'ID'"),
    "robot config missing": (_none, [*GEN, "demo", *F, "--robot-config", "{w}/none.toml"],
                             "none.toml: no such file"),
    "robot config malformed": (_file("robot.toml", "[axes.x\n"), [*GEN, "demo", *F, *R],
                               "not valid TOML"),
    "robot config unknown key": (_file("robot.toml", "[axes.x]\nmax_speed = 1\n"),
                                 [*GEN, "demo", *F, *R], "unknown key 'axes.x.max_speed'"),
    "robot config text value": (_file("robot.toml", '[ankle]\nx_m = "far"\n'),
                                [*GEN, "demo", *F, *R], "'ankle.x_m' must be a number"),
    "robot config min above max": (_file("robot.toml", "[axes.y]\nmin_m = 2.0\n"),
                                   [*GEN, "demo", *F, *R], "axis y has min >= max"),
    "robot config zero speed": (_file("robot.toml", "[axes.alpha]\nmax_speed_deg_s = 0\n"),
                                [*GEN, "demo", *F, *R], "needs positive speed"),
    "robot limit violated": (_file("robot.toml", "[axes.y]\nmax_speed_m_s = 0.001\n"),
                             [*GEN, "demo", *F, *R], "axis y: speed "),
    "robot range violated": (_file("robot.toml", "[axes.x]\nmax_m = 0.1\n"),
                             [*GEN, "demo", *F, *R], "axis x: position "),
    "preview missing profile": (_none, [*PREVIEW, "nobody", *F], "profile 'nobody' not found"),
    "preview bad forces": (_forces(ROWS[:3]), [*PREVIEW, "demo", *F], "needs 5 rows"),
    "preview infeasible": (_forces(["0,257.59,20.79,300,89.09", *ROWS[1:]]),
                           [*PREVIEW, "demo", *F], "posture 0: horizontal foot force"),
    "preview bad duration": (_none, [*PREVIEW, "demo", *F, "--duration", "0"], "duration 0.0 s"),
    "preview out without viewer": (_none, [*PREVIEW, "demo", *F, "--out", "x.csv"],
                                   "needs --viewer rerun or meshcat"),
    "preview bad robot config": (_file("robot.toml", "nonsense = 1\n"),
                                 [*PREVIEW, "demo", *F, *R], "unknown key 'nonsense'"),
}  # fmt: skip


def _args(case: str, work: Path) -> list[str]:
    _, args, _ = BAD_INPUTS[case]
    forces = work / "forces.csv" if (work / "forces.csv").exists() else SUBJECT3_FORCES
    out = [a.replace("{w}", str(work)).replace("{forces}", str(forces)) for a in args]
    return [*out, "--profiles-dir", str(work / "profiles")]


@pytest.mark.parametrize("existing_out", [False, True], ids=["new-out", "existing-out"])
@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input(
    case: str, existing_out: bool, runner: CliRunner, profiles_dir: Path, tmp_path: Path
) -> None:
    setup, _, phrase = BAD_INPUTS[case]
    work = profiles_dir.parent
    assert work == tmp_path
    setup(work)
    args = _args(case, work)
    if "--out" not in args and args[:2] == GEN:
        out = work / "lift.json"
        if existing_out:
            out.write_text("a lift the technician approved\n", encoding="utf-8")
        args = [*args, "--out", str(out)]
    elif existing_out and "--out" in args:
        target = Path(args[args.index("--out") + 1])
        (target if target.is_absolute() else work / target).write_text("kept\n", encoding="utf-8")
    before = snapshot(work)
    line = assert_bad_input(runner.invoke(app, args))
    assert phrase in line, line
    assert snapshot(work) == before  # nothing written, nothing overwritten


def test_unwritable_out_is_bad_input(runner: CliRunner, profiles_dir: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    result = runner.invoke(app, _generate(profiles_dir, "--out", str(blocker / "lift.csv")))
    assert result.exit_code == 2
    lines = result.stderr.splitlines()
    assert lines[-1].startswith("liftcli: error: cannot write ")
    assert all(line.startswith("liftcli: warning:") for line in lines[:-1])
    assert "Traceback" not in result.stdout + result.stderr
    assert blocker.read_text(encoding="utf-8") == "x"


def test_a_second_preview_in_one_process_draws_as_the_first(
    runner: CliRunner, profiles_dir: Path
) -> None:
    """plotext's clear_figure() leaves state behind: each plot starts from a new figure."""
    argv = ["trajectory", "preview", "subject3", "--forces", str(SUBJECT3_FORCES),
            "--profiles-dir", str(profiles_dir), "--width", "80", "--height", "30"]  # fmt: skip
    first = runner.invoke(app, argv)
    second = runner.invoke(app, argv)
    assert first.stdout == second.stdout
