"""CLI: replay, trajectory preview --viewer, review, review compare, logs list; bad inputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import BARE_SESSION, BUNDLED_PROFILES, assert_bad_input, bare_mcap, copy_recording
from typer.testing import CliRunner

from liftcli.cli.app import app

PLAN = ["demo", "--profiles-dir", str(BUNDLED_PROFILES)]


def invoke(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def sessions(
    demo_session: tuple[Path, dict[str, Any]], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Path]:
    """Three recorded sessions: two complete 15 s lifts and one stopped early (the demo's
    shortest lift on the default robot is 14.7 s). "a" is the plain one, recorded once per run
    (conftest's demo_session)."""
    root = tmp_path_factory.mktemp("logs")
    out = {"a": copy_recording(demo_session[0], root / "demo" / "a.mcap")}
    for name, extra in (("b", ["--control", "compliant"]), ("stop", ["--fault", "chest-spike@3"])):
        path = root / "demo" / f"{name}.mcap"
        result = invoke("session", "run", *PLAN, "--robot", "mock", "--speed", "max",
                        "--duration", "15", "--out", str(path), *extra)  # fmt: skip
        assert result.exit_code == (3 if name == "stop" else 0), result.stderr  # 3: stopped
        assert path.is_file()
        out[name] = path
    return out


@pytest.fixture(scope="module")
def csvs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("csv")
    out = {}
    for name, duration, rate in (
        ("fifteen", "15", "100"),
        ("fifteen50", "15", "50"),
        ("long", "26", "100"),
    ):
        path = root / f"{name}.csv"
        result = invoke("trajectory", "generate", *PLAN, "--duration", duration, "--rate", rate,
                        "--out", str(path))  # fmt: skip
        assert result.exit_code == 0, result.stderr
        out[name] = path
    return out


@pytest.mark.slow
def test_replay_to_rrd_and_html(sessions: dict[str, Path], tmp_path: Path) -> None:
    rrd = tmp_path / "a.rrd"
    result = invoke("replay", str(sessions["a"]), "--viewer", "rerun", "--out", str(rrd))
    assert result.exit_code == 0, result.stderr
    assert result.stdout.startswith(f"wrote {rrd} (rerun, ")
    assert rrd.stat().st_size > 10_000
    html = tmp_path / "a.html"
    result = invoke("replay", str(sessions["stop"]), "--viewer", "meshcat", "--save", str(html))
    assert result.exit_code == 0, result.stderr
    assert "meshcat" in result.stdout and html.read_text().startswith("<!DOCTYPE html>")


@pytest.mark.slow
def test_replay_bad_inputs(sessions: dict[str, Path], tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording")
    line = assert_bad_input(invoke("replay", str(text), "--out", str(tmp_path / "x.rrd")))
    assert "not an MCAP file" in line
    line = assert_bad_input(invoke("replay", str(tmp_path / "missing.mcap")))
    assert "no such file" in line
    foreign = bare_mcap(tmp_path / "foreign.mcap", BARE_SESSION)
    line = assert_bad_input(invoke("replay", str(foreign), "--save", str(tmp_path / "x.rrd")))
    assert "no /state messages" in line
    # an --out name the viewer cannot write: refused before reading anything
    line = assert_bad_input(
        invoke(
            "replay", str(sessions["a"]), "--viewer", "meshcat", "--out", str(tmp_path / "x.rrd")
        )
    )
    assert ".html" in line and line.startswith("liftcli: error: --out ")
    line = assert_bad_input(invoke("replay", str(sessions["a"]), "--viewer", "vlc"))
    assert "vlc" in line
    assert not list(tmp_path.glob("*.rrd")) and not list(tmp_path.glob(".*tmp"))


@pytest.mark.slow
def test_preview_in_the_viewers(tmp_path: Path) -> None:
    for viewer, name in (("rerun", "p.rrd"), ("meshcat", "p.html")):
        out = tmp_path / name
        result = invoke("trajectory", "preview", *PLAN, "--viewer", viewer, "--out", str(out))
        assert result.exit_code == 0, result.stderr
        assert result.stdout == f"wrote {out} ({viewer}, 2601 frames, 26 s)\n"
        assert out.stat().st_size > 10_000
    result = invoke("trajectory", "preview", *PLAN)  # the terminal view stays the default
    assert result.exit_code == 0 and "C4" in result.stdout
    line = assert_bad_input(
        invoke("trajectory", "preview", *PLAN, "--out", str(tmp_path / "t.rrd"))
    )
    assert "--viewer rerun or meshcat" in line
    # --save is kept as an alias of --out
    alias = tmp_path / "alias.rrd"
    result = invoke("trajectory", "preview", *PLAN, "--viewer", "rerun", "--save", str(alias))
    assert result.exit_code == 0 and alias.is_file(), result.stderr
    line = assert_bad_input(
        invoke(
            "trajectory", "preview", *PLAN, "--viewer", "rerun", "--save", str(tmp_path / "p.png")
        )
    )
    assert ".rrd" in line


@pytest.mark.slow  # over 0.3 s of CPU
def test_review_session_json(sessions: dict[str, Path]) -> None:
    result = invoke("review", str(sessions["a"]), "--json")
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["format"] == "liftcli-review" and doc["kind"] == "session"
    assert [p["phase"] for p in doc["phases"]] == ["C0-C1", "C1-C2", "C2-C3", "C3-C4"]
    assert set(doc["phases"][0]) >= {"x_mm", "alpha_deg", "chest_n", "foot_y_n"}
    assert set(doc["tracking_error"]) == {"x_mm", "y_mm", "alpha_deg"}
    assert doc["time_above_limit_s"]["chest_n"]["seconds"] == 0.0
    assert doc["reference"] is None
    assert json.loads(invoke("review", "--json", str(sessions["a"])).stdout) == doc
    # against another session, and against itself
    result = invoke("review", str(sessions["a"]), "--reference", str(sessions["b"]), "--json")
    assert result.exit_code == 0, result.stderr
    devs = json.loads(result.stdout)["reference"]["deviation_percent"]
    assert set(devs) == {"x", "y", "alpha", "chest"} and all(v >= 0 for v in devs.values())
    same = json.loads(invoke("review", str(sessions["a"]), "--reference", str(sessions["a"]),
                             "--json").stdout)["reference"]["deviation_percent"]  # fmt: skip
    assert same == {"x": 0.0, "y": 0.0, "alpha": 0.0, "chest": 0.0}


@pytest.mark.slow
def test_review_session_table(sessions: dict[str, Path], csvs: dict[str, Path]) -> None:
    result = invoke("review", str(sessions["stop"]))
    assert result.exit_code == 0, result.stderr
    assert "protective-stop" in result.stdout and "time above each limit" in result.stdout
    stop = json.loads(invoke("review", str(sessions["stop"]), "--json").stdout)
    assert stop["time_above_limit_s"]["chest_n"]["seconds"] > 0
    result = invoke("review", str(sessions["a"]), "--reference", str(csvs["fifteen"]))
    assert result.exit_code == 0, result.stderr
    assert "average deviation" in result.stdout


@pytest.mark.slow  # its fixture records three sessions
def test_review_bad_inputs(
    sessions: dict[str, Path], csvs: dict[str, Path], tmp_path: Path
) -> None:
    line = assert_bad_input(invoke("review", str(sessions["a"]), "--reference", str(csvs["long"])))
    assert "same time span" in line
    line = assert_bad_input(
        invoke("review", str(sessions["a"]), "--reference", str(sessions["stop"]))
    )
    assert "same time span" in line
    line = assert_bad_input(invoke("review", str(csvs["fifteen"])))
    assert "not an MCAP file" in line
    line = assert_bad_input(invoke("review", str(tmp_path / "none.mcap")))
    assert "no such file" in line


HEADER = "t_s,x_m,y_m,alpha_deg,vx_m_s,vy_m_s,valpha_deg_s\n"
BAD_CSVS = [
    ("empty", "", "empty file"),
    ("header-only", HEADER, "no samples after the header"),
    ("blank-rows", HEADER + "\n\n", "no samples after the header"),
    ("short-rows", HEADER + "0,1\n1,2\n", "rows must have 7 values"),
    ("ragged", HEADER + "0,0,0,0,0,0,0\n1,2\n", "not a trajectory CSV"),
    ("text", HEADER + "a,b,c,d,e,f,g\n", "not a trajectory CSV"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "text", "message"), BAD_CSVS, ids=[c[0] for c in BAD_CSVS])
def test_review_refuses_a_malformed_csv_in_one_line(
    sessions: dict[str, Path], csvs: dict[str, Path], tmp_path: Path, name: str, text: str,
    message: str,
) -> None:  # fmt: skip
    """A malformed CSV is one error line (no numpy warning), as reference and in compare."""
    bad = tmp_path / f"{name}.csv"
    bad.write_text(text, encoding="utf-8")
    line = assert_bad_input(invoke("review", str(sessions["a"]), "--reference", str(bad)))
    assert message in line and bad.name in line
    line = assert_bad_input(invoke("review", "compare", str(csvs["fifteen"]), str(bad)))
    assert message in line and bad.name in line
    line = assert_bad_input(invoke("review", "compare", str(bad), str(csvs["fifteen"])))
    assert message in line and bad.name in line


def test_review_compare(csvs: dict[str, Path]) -> None:
    result = invoke("review", "compare", str(csvs["fifteen"]), str(csvs["fifteen50"]), "--json")
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["kind"] == "trajectory"
    devs = doc["reference"]["deviation_percent"]
    # the same lift sampled at 50 and 100 Hz: the same trajectory on the common grid
    assert devs and all(v == pytest.approx(0.0, abs=1e-6) for v in devs.values())
    assert np.isclose(doc["phases"][3]["t_end_s"], 15.0)
    result = invoke("review", "compare", str(csvs["fifteen"]), str(csvs["fifteen50"]))
    assert result.exit_code == 0 and "average deviation" in result.stdout
    # each lift's phases in a table of its own, named (one table, A's, read as both before)
    assert f"per lift phase: A, {csvs['fifteen']}" in result.stdout
    assert f"per lift phase: B, {csvs['fifteen50']}" in result.stdout
    line = assert_bad_input(invoke("review", "compare", str(csvs["fifteen"]), str(csvs["long"])))
    assert "same time span" in line and "long.csv" in line


@pytest.mark.slow  # its fixture records three sessions
def test_logs_list(sessions: dict[str, Path], tmp_path: Path) -> None:
    root = sessions["a"].parent.parent
    result = CliRunner().invoke(app, ["logs", "list", str(root)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.stderr
    for name in ("a.mcap", "b.mcap", "stop.mcap"):
        assert name in result.stdout
    assert "completed" in result.stdout and "protective-stop" in result.stdout
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no recordings" in invoke("logs", "list", str(empty)).stdout
    assert "no such folder" in assert_bad_input(invoke("logs", "list", str(tmp_path / "nope")))


@pytest.mark.slow
def test_logs_list_on_a_machine_with_no_recordings_yet(
    sessions: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No DIR and no ./logs (nothing recorded yet) is an answer, not an error."""
    monkeypatch.chdir(tmp_path)
    result = invoke("logs", "list")
    assert result.exit_code == 0, result.stderr
    assert result.stdout == "no recordings yet in logs\n" and result.stderr == ""
    # the default folder, once a session has made it, is listed
    (tmp_path / "logs" / "demo").mkdir(parents=True)
    (tmp_path / "logs" / "demo" / "a.mcap").write_bytes(sessions["a"].read_bytes())
    result = CliRunner().invoke(app, ["logs", "list"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.stderr
    assert "demo/a.mcap" in result.stdout and "completed" in result.stdout
    # a DIR the user named is still checked
    assert "no such folder" in assert_bad_input(invoke("logs", "list", "logz"))


@pytest.mark.subprocess
def test_viewer_commands_stay_light() -> None:
    """Parsing the viewer commands imports neither a viewer nor numpy."""
    code = (
        "import sys\n"
        "from liftcli.cli.app import app\n"
        "for args in (['replay', '--help'], ['review', '--help'], ['review', 'compare', '-h']):\n"
        "    try:\n"
        "        app(args, prog_name='liftcli')\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('rerun', 'meshcat', 'numpy', 'mcap')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"


MISSING = [("rerun", "rerun", "x.rrd"), ("meshcat", "meshcat", "x.html")]


@pytest.mark.slow  # its fixture records three sessions
@pytest.mark.parametrize(("module", "viewer", "name"), MISSING)
def test_a_missing_viewer_says_how_to_install_it(
    module: str,
    viewer: str,
    name: str,
    sessions: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, module, None)  # import now raises ImportError
    line = assert_bad_input(
        invoke("replay", str(sessions["a"]), "--viewer", viewer, "--save", str(tmp_path / name))
    )
    assert "pip install 'liftcli[viewer]'" in line
    assert not (tmp_path / name).exists()


@pytest.mark.subprocess
def test_live_meshcat_viewer_prints_its_address_and_stops_on_ctrl_c(
    sessions: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    from liftcli.replay import meshcat_view, views

    started: list[meshcat_view.LiveView] = []
    real_serve = meshcat_view.serve

    def serve(scene, max_frames=meshcat_view.MAX_FRAMES):  # type: ignore[no-untyped-def]
        live = real_serve(scene, max_frames)
        started.append(live)
        return live

    def interrupt(_: float) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(meshcat_view, "serve", serve)
    monkeypatch.setattr(views.time, "sleep", interrupt)
    result = invoke("replay", str(sessions["a"]), "--viewer", "meshcat")
    assert result.exit_code == 0, result.stderr
    assert result.stdout.startswith("meshcat viewer at http://127.0.0.1:")
    assert "press Ctrl+C" in result.stdout
    assert "stopped the meshcat viewer (Ctrl-C)" in result.stderr
    (live,) = started
    assert live._proc.poll() is not None  # the server is gone


@pytest.mark.parametrize("command", [["replay"], ["trajectory", "preview"]])
def test_viewer_help_says_what_is_drawn_and_how_it_ends(command: list[str]) -> None:
    """--help promises a limit only for the forces that have one (the chest and armpit, in
    liftcli.session.safety), names --out with its alias, and says the viewer is private."""
    text = " ".join(invoke(*command, "--help").stdout.split())
    assert "--out" in text and "--save" in text
    assert "four forces with their limits" not in text
    assert "chest" in text and "floor" in text and "armpit" in text and "no limit" in text
    assert "127.0.0.1" in text and "SIGTERM" in text
