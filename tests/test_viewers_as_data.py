"""Viewers as code plus data: the meshcat page's HTML, CSS and JS are package data, filled in
with escaped values and naming no flag; its server is a module; and a rerun viewer that cannot
open its window is refused in one line before replay says it is open."""

from __future__ import annotations

import dataclasses
import io
import os
import re
import stat
import sys
from importlib import resources
from pathlib import Path
from string import Template
from typing import Any

import pytest
from conftest import BUNDLED_PROFILES, assert_bad_input

from liftcli.cli.app import app
from liftcli.errors import ViewerUnavailableError
from liftcli.pipeline import plan
from liftcli.replay import meshcat_server, meshcat_view, rerun_view
from liftcli.replay.scene import trajectory_scene

PAGE_FILES = ("page.html", "page.css", "page.js", "offline.js", "live.js")
FLAG = re.compile(r"--[a-z]")  # as tests/test_architecture.py reads a flag


@pytest.fixture(scope="module")
def scene() -> Any:
    # 5 Hz: a page of 131 frames renders in milliseconds; the page's text is the same
    return trajectory_scene(plan("demo", profiles_folder=BUNDLED_PROFILES), 5.0)


def test_the_page_files_are_package_data() -> None:
    folder = resources.files("liftcli.replay") / meshcat_view.PAGE_FILES
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(PAGE_FILES)
    for name in PAGE_FILES:
        assert meshcat_view.page_file(name) == (folder / name).read_text(encoding="utf-8")
        assert meshcat_view.page_file(name).strip()
    assert "$" not in meshcat_view.page_file("page.js") + meshcat_view.page_file("page.css")


def test_a_missing_page_file_is_one_line_not_a_traceback() -> None:
    from liftcli.errors import LiftError

    with pytest.raises(LiftError, match=r"meshcat_page/gone\.html.*reinstall liftcli"):
        meshcat_view.page_file("gone.html")


def _placeholders(name: str) -> set[str]:
    return set(Template(meshcat_view.page_file(name)).get_identifiers())


def assert_filled_in(page: str, title: str) -> None:
    """No placeholder of page.html or offline.js left, and the files' texts where they go."""
    for name in _placeholders("page.html") | _placeholders("offline.js"):
        assert f"${name}" not in page and "${" + name + "}" not in page
    assert page.startswith("<!DOCTYPE html>") and page.endswith("</html>\n")
    assert f"<style>{meshcat_view.page_file('page.css').removesuffix(chr(10))}</style>" in page
    assert meshcat_view.page_file("page.js").removesuffix("\n") in page
    assert f"<title>{title}</title>" in page


def test_the_live_page_renders_with_no_placeholder_left(scene: Any) -> None:
    assert _placeholders("page.html") == {
        "title", "comfort", "legend", "style", "viewer", "view", "script", "start",
    }  # fmt: skip
    assert _placeholders("offline.js") == {"commands"}
    live = meshcat_view.live_page_html(scene)
    assert_filled_in(live, scene.title)
    assert meshcat_view.page_file("live.js").strip() in live
    assert '<script src="main.min.js"></script>' in live
    assert meshcat_view.COMMANDS_START not in live


@pytest.mark.slow  # imports meshcat (0.4 s)
def test_the_saved_page_renders_with_no_placeholder_left(scene: Any) -> None:
    offline = meshcat_view.render_html(scene)
    assert_filled_in(offline, scene.title)
    assert meshcat_view.COMMANDS_START in offline
    assert len(meshcat_view.decode_html_commands(offline)) > 100  # every shape and the animation


def test_a_title_is_escaped_and_never_read_as_a_placeholder(scene: Any) -> None:
    odd = dataclasses.replace(scene, title="$view ${script} </script><b>&")
    page = meshcat_view.live_page_html(odd)
    assert page.count("$view ${script} &lt;/script&gt;&lt;b&gt;&amp;") == 3  # title, bar, message
    assert "<b>&" not in page
    # the view's JSON cannot end the script either
    assert "</script><b>" not in page


def test_the_page_names_no_flag(scene: Any) -> None:
    """The page is the core's: it says what to do in words (cli/flags.py spells flags)."""
    for name in PAGE_FILES:
        assert not FLAG.search(meshcat_view.page_file(name)), name
    page = meshcat_view.live_page_html(scene)
    assert not FLAG.search(page), FLAG.findall(page)
    assert "open the recording in rerun" in page


def test_the_server_reads_the_page_its_parent_sends() -> None:
    page = "<p>caf\u00e9 \u2014 10 kg</p>\n".encode()
    stream = io.BytesIO(b"%d\n" % len(page) + page + b"what follows is not the page")
    assert meshcat_server.read_page(stream) == page
    # the server runs by its path, its own module, not a string handed to ``python -c``
    assert Path(meshcat_view._server_path()) == Path(meshcat_server.__file__).resolve()
    assert not [v for v in vars(meshcat_view).values() if isinstance(v, str) and "tornado" in v]


# ---------------------------------------------------------------------------------------------
# The rerun probe: a viewer that listens and then cannot open its window.

FAKE_VIEWER = """#!{python}
import socket, sys, time
args = sys.argv[1:]
port = int(args[args.index("--port") + 1])
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("127.0.0.1", port))
s.listen()  # rerun listens before it opens its window
if {dies}:
    time.sleep(0.2)
    print("Error: app creation error: The GPU/graphics driver is lacking some abilities: "
          "Adapter does not support drawing to texture format R32Float.", file=sys.stderr)
    sys.exit(1)
while True:
    time.sleep(1)
"""


def fake_viewer(folder: Path, *, dies: bool) -> Path:
    """An executable that plays the rerun viewer: listens on ``--port``, then exits as rerun
    does on a GPU adapter it cannot draw with (``dies``), or stays up."""
    exe = folder / ("rerun-dies" if dies else "rerun-stays")
    exe.write_text(FAKE_VIEWER.format(python=sys.executable, dies=dies))
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


@pytest.mark.realtime  # waits 1.5 s of wall clock for the viewer to settle
@pytest.mark.subprocess  # a stand-in viewer
def test_the_probe_refuses_a_viewer_that_exits_as_it_opens(tmp_path: Path) -> None:
    with pytest.raises(ViewerUnavailableError) as info:
        rerun_view.probe(executable=fake_viewer(tmp_path, dies=True))
    message = str(info.value)
    assert message.startswith("the rerun viewer could not start (Error: app creation error:")
    assert "R32Float" in message and "\n" not in message
    assert message.endswith("write the view to a .rrd file instead")


@pytest.mark.realtime  # waits 1.5 s of wall clock for the viewer to settle
@pytest.mark.subprocess  # a stand-in viewer
def test_the_probe_passes_a_viewer_that_stays_up_and_ends_it(tmp_path: Path) -> None:
    live = rerun_view.start_viewer(fake_viewer(tmp_path, dies=False))
    try:
        assert live.running() and rerun_view._accepts(live.port)
    finally:
        live.close()
    assert not live.running() and not rerun_view._accepts(live.port)
    rerun_view.probe(executable=fake_viewer(tmp_path, dies=False))  # opens: no error


@pytest.mark.realtime  # waits 1.5 s of wall clock for the viewer to settle
@pytest.mark.subprocess  # a stand-in viewer
@pytest.mark.parametrize("command", ["replay", "preview"])
def test_a_viewer_that_cannot_open_is_one_line_and_never_said_open(
    command: str,
    demo_session: tuple[Path, dict[str, Any]],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from typer.testing import CliRunner

    exe = fake_viewer(tmp_path, dies=True)
    monkeypatch.setattr(rerun_view, "viewer_executable", lambda: exe)
    monkeypatch.setenv("DISPLAY", ":0")  # a display, so the viewer is started
    monkeypatch.setattr(sys, "platform", "linux")
    args = (
        ["replay", str(demo_session[0]), "--profiles-dir", str(BUNDLED_PROFILES)]
        if command == "replay"
        else ["trajectory", "preview", "demo", "--profiles-dir", str(BUNDLED_PROFILES)]
    )
    result = CliRunner().invoke(app, [*args, "--viewer", "rerun"])
    line = assert_bad_input(result)  # exit 2, one line, no traceback, nothing on stdout
    assert line.startswith("liftcli: error: the rerun viewer could not start (Error: app creation")
    assert "R32Float" in line and "--out FILE.rrd" in line
    assert "open" not in result.stdout
    assert not [p for p in Path("/proc").glob("[0-9]*") if _runs(p, exe)]


def _runs(proc: Path, exe: Path) -> bool:
    try:
        return str(exe) in (proc / "cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return False


def test_the_display_is_read_from_the_environment_given(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not rerun_view.has_display()
    assert rerun_view.has_display({"DISPLAY": ":5"})
    assert not rerun_view.has_display({**os.environ})
    with pytest.raises(ViewerUnavailableError, match="no display"):
        rerun_view.probe({})
