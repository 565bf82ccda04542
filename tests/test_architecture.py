"""The layering rules, read from the source: the core knows no CLI flags, the robot layer does
not import the planner, and the CLI's defaults are the core's."""

from __future__ import annotations

import ast
import functools
import inspect
import re
from pathlib import Path
from typing import Any

import pytest
from conftest import cli_command

from liftcli.cli.flags import FLAGS, flag
from liftcli.errors import OPTION_WORDS, InputError, LiftError, Remedy, render_parts

PACKAGE = Path(__file__).resolve().parents[1] / "liftcli"
FLAG = re.compile(r"--[a-z]")

# Literals that spell a flag and are not a message of liftcli's: (module, the literal's start).
ALLOWED = {
    # the rerun viewer's own command line (liftcli starts the executable itself)
    ("replay/rerun_view.py", "--bind"): "argv of the rerun executable",
    ("replay/rerun_view.py", "--port"): "argv of the rerun executable",
    ("replay/rerun_view.py", "--expect-data-soon"): "argv of the rerun executable",
    ("replay/rerun_view.py", "--hide-welcome-screen"): "argv of the rerun executable",
}


def core_modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.relative_to(PACKAGE).parts[0] != "cli")


def _string_statements(tree: ast.AST) -> set[int]:
    """Docstrings (a module's, a class's, a function's) and attribute docstrings: every string
    that stands alone as a statement is documentation, never a message."""
    return {
        id(node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr)
        and isinstance(node.value, ast.Constant)
        and isinstance(node.value.value, str)
    }


def flag_literals(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docs = _string_statements(tree)
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in docs
        and FLAG.search(node.value)
    ]


def _allowed(rel: str, literal: str) -> bool:
    return any(rel == module and literal.startswith(start) for module, start in ALLOWED)


@pytest.mark.slow  # over 0.3 s of CPU
def test_the_core_spells_no_cli_flag() -> None:
    """A core message names a setting as a Remedy (liftcli.errors); cli/flags.py spells it."""
    found = []
    for path in core_modules():
        rel = path.relative_to(PACKAGE).as_posix()
        found += [
            f"liftcli/{rel}:{line}: {text[:80]!r}"
            for line, text in flag_literals(path)
            if not _allowed(rel, text)
        ]
    assert found == [], "\n".join(found)


def test_every_allowed_literal_still_exists() -> None:
    """An allowlist entry whose literal is gone is removed, not kept to hide a new one."""
    for module, start in ALLOWED:
        literals = [text for _line, text in flag_literals(PACKAGE / module)]
        assert any(t.startswith(start) for t in literals), (module, start)


def test_the_scan_finds_a_flag_in_a_message_and_skips_docstrings(tmp_path: Path) -> None:
    source = tmp_path / "m.py"
    source.write_text(
        '"""Module doc: --force."""\n'
        "def f():\n"
        '    """Doc: --out."""\n'
        '    x = 1\n    """Attribute doc: --json."""\n'
        '    raise ValueError(f"{x}: pass --force")\n'
    )
    assert [text for _line, text in flag_literals(source)] == [": pass --force"]


def _remedy_options() -> set[str]:
    options = set()
    for path in core_modules():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id == "Remedy"
            ):
                first = node.args[0] if node.args else None
                if isinstance(first, ast.Constant):  # verdict.py names the limits in a loop
                    options.add(first.value)
    return options


def _cli_flags() -> set[str]:
    names: set[str] = set()

    def walk(command: Any) -> None:
        for param in command.params:
            names.update(o for o in param.opts if o.startswith("--"))
        for sub in getattr(command, "commands", {}).values():
            walk(sub)

    walk(cli_command())
    return names


@pytest.mark.slow
def test_every_remedy_option_has_words_and_a_real_flag() -> None:
    used = _remedy_options()
    assert used, "the scan found no Remedy"
    assert used <= set(OPTION_WORDS), sorted(used - set(OPTION_WORDS))
    assert used <= set(FLAGS), sorted(used - set(FLAGS))
    assert set(FLAGS) <= set(OPTION_WORDS)
    unknown = set(FLAGS.values()) - _cli_flags()
    assert unknown == set(), f"flags no command has: {sorted(unknown)}"


def test_a_message_reads_in_words_in_the_core_and_with_flags_at_the_edge() -> None:
    exc = InputError(
        "cells too many; ",
        Remedy("steps", text="use fewer {option}"),
        " or ",
        Remedy(
            "duration_s", 14.7, "at least {value:g} s ({option} {value:g})", "at least {value:g} s"
        ),
    )
    assert str(exc) == "cells too many; use fewer steps or at least 14.7 s"
    assert (
        exc.render(flag) == "cells too many; use fewer --steps or at least 14.7 s (--duration 14.7)"
    )
    assert [r.option for r in exc.remedies] == ["steps", "duration_s"]
    exc.extend(" (model forces: extrapolated)")
    assert str(exc).endswith("14.7 s (model forces: extrapolated)")
    assert exc.render(flag).endswith("(--duration 14.7) (model forces: extrapolated)")


def test_a_value_with_braces_is_never_read_as_a_placeholder() -> None:
    odd = Path("/tmp/{option}{value}.csv")
    exc = InputError(Remedy("out", odd, "{option} {value}"), f": {odd} is odd")
    assert str(exc) == f"the output file {odd}: {odd} is odd"
    assert exc.render(flag) == f"--out {odd}: {odd} is odd"
    assert render_parts(["{x}"]) == "{x}"


def test_an_error_of_one_string_is_as_before() -> None:
    exc = LiftError("plain words")
    assert str(exc) == exc.render(flag) == "plain words" and exc.args == ("plain words",)
    assert LiftError().render(flag) == ""


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_the_robot_layer_does_not_import_the_planner() -> None:
    offenders = [
        p.name
        for p in sorted((PACKAGE / "robot").glob("*.py"))
        if "liftcli.pipeline" in _imports(p)
    ]
    assert offenders == []


def _defaults(path: str) -> dict[str, object]:
    """The defaults of a command's options, by flag: ``path`` like ``"session run"`` (in the
    app as click's objects, built once per run: conftest's cli_command)."""
    command: Any = cli_command()
    for word in path.split():
        command = command.commands[word]
    return {o: p.default for p in command.params for o in p.opts if o.startswith("--")}


def test_the_cli_defaults_are_the_cores() -> None:
    from liftcli.link.check import check_robot
    from liftcli.link.conformance import run_conformance
    from liftcli.link.emulator import TARE_MAX_LOAD_N
    from liftcli.mechanics.compensation import PAPER_DURATION_S
    from liftcli.mechanics.trajectory import DEFAULT_RATE_HZ
    from liftcli.pipeline import plan

    core = inspect.signature(plan).parameters
    assert core["duration_s"].default == PAPER_DURATION_S
    assert core["rate_hz"].default == DEFAULT_RATE_HZ
    for command in ("trajectory generate", "trajectory preview", "trajectory envelope"):
        assert _defaults(command)["--duration"] == PAPER_DURATION_S, command
    assert _defaults("trajectory generate")["--rate"] == DEFAULT_RATE_HZ
    run = _defaults("session run")
    assert (run["--duration"], run["--rate"]) == (PAPER_DURATION_S, DEFAULT_RATE_HZ)
    emulate = _defaults("robot emulate")
    assert emulate["--duration"] == PAPER_DURATION_S
    assert emulate["--tare-limit"] == TARE_MAX_LOAD_N
    check = inspect.signature(check_robot).parameters
    assert _defaults("robot check")["--rate"] == check["rate_hz"].default
    assert _defaults("robot check")["--duration"] == check["duration_s"].default
    conformance = inspect.signature(run_conformance).parameters
    assert _defaults("robot conformance")["--rate"] == conformance["rate_hz"].default


def test_model_train_defaults_are_the_training_configs() -> None:
    """numpy stays out of ``liftcli --help``, so the CLI writes these numbers; they must agree."""
    from liftcli.forces.training import TrainConfig

    train = _defaults("model train")
    config = TrainConfig()
    assert (train["--members"], train["--hidden"], train["--seed"], train["--max-epochs"]) == (
        config.members,
        config.hidden,
        config.seed,
        config.max_epochs,
    )


def _import_nodes(tree: ast.Module, local: bool) -> list[ast.stmt]:
    """The import statements that run when the module (``local``: or any of its functions)
    runs; those under ``if TYPE_CHECKING:`` never do."""
    if not local:
        out: list[ast.stmt] = []
        for node in tree.body:
            if isinstance(node, ast.If):
                if "TYPE_CHECKING" not in ast.unparse(node.test):
                    out += node.body
            else:
                out.append(node)
        return out
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped |= {id(n) for b in node.body for n in ast.walk(b)}
    return [n for n in ast.walk(tree) if isinstance(n, ast.stmt) and id(n) not in skipped]


@functools.cache  # read-only for its callers: the package is parsed once per way of reading
def _module_imports(package: Path = PACKAGE, *, local: bool = False) -> dict[str, set[str]]:
    """Each liftcli module -> the liftcli modules it imports when it is imported (module-level
    imports; with ``local``, its functions' imports too), TYPE_CHECKING blocks left out: they
    never run. ``from liftcli.cli import flags`` imports the module ``liftcli.cli.flags`` (the
    package's ``__init__`` runs before any of its modules, whichever way they are named: that
    is no edge of its own); ``from liftcli.cli import main`` imports ``liftcli.cli``."""
    names = {
        ".".join(("liftcli", *p.relative_to(package).with_suffix("").parts)).removesuffix(
            ".__init__"
        ): p
        for p in package.rglob("*.py")
    }
    graph: dict[str, set[str]] = {}
    for name, path in names.items():
        found: set[str] = set()
        for n in _import_nodes(ast.parse(path.read_text()), local):
            if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("liftcli"):
                for a in n.names:
                    sub = f"{n.module}.{a.name}"
                    found |= {sub if sub in names else n.module} & names.keys()
            elif isinstance(n, ast.Import):
                found |= {a.name for a in n.names} & names.keys()
        graph[name] = found - {name}
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The graph's circles: each set of modules that all reach one another, sorted."""

    def reaches(start: str) -> set[str]:
        seen: set[str] = set()
        todo = list(graph[start])
        while todo:
            m = todo.pop()
            if m not in seen:
                seen.add(m)
                todo.extend(graph.get(m, ()))
        return seen

    reach = {m: reaches(m) for m in graph}
    circles = {
        tuple(sorted({m} | {n for n in reach[m] if m in reach[n]})) for m in graph if m in reach[m]
    }
    return sorted(list(c) for c in circles)


def _said(graph: dict[str, set[str]], circles: list[list[str]]) -> str:
    """Each circle's modules and the imports that join them."""
    lines = []
    for c in circles:
        lines.append(f"{len(c)} modules: {', '.join(c)}")
        lines += [f"    {a} -> {b}" for a in c for b in sorted(graph[a] & set(c))]
    return "\n".join(lines)


@pytest.mark.slow
def test_no_import_circles() -> None:
    """No module imports, through any chain, a module that imports it back: counting the
    imports inside functions too (the lazy imports that keep ``liftcli --help`` fast hide a
    circle from Python, not from a reader)."""
    graph = _module_imports(local=True)
    circles = _circles(graph)
    assert not circles, f"import circles:\n{_said(graph, circles)}"


def test_the_circle_scan_sees_imports_inside_functions(tmp_path: Path) -> None:
    """The scan behind :func:`test_no_import_circles` finds a circle closed by a function's
    import, names its modules, and leaves TYPE_CHECKING imports and a package's own
    ``__init__`` out."""
    package = tmp_path / "liftcli"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("def main():\n    from liftcli.sub import app\n")
    (package / "sub" / "__init__.py").write_text("")
    (package / "sub" / "app.py").write_text("from liftcli.sub import flags\n")
    (package / "sub" / "flags.py").write_text("")
    (package / "a.py").write_text("import liftcli.b\n")
    (package / "b.py").write_text("def f():\n    if True:\n        from liftcli import a\n")
    (package / "c.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from liftcli import a\n"
        "def g():\n    if TYPE_CHECKING:\n        import liftcli.b\n"
    )
    (package / "d.py").write_text("import liftcli.c\n")
    graph = _module_imports(package, local=True)
    assert graph["liftcli.b"] == {"liftcli.a"} and graph["liftcli.c"] == set()
    assert graph["liftcli.sub.app"] == {"liftcli.sub.flags"}
    assert _module_imports(package)["liftcli.b"] == set()  # module level only
    circles = _circles(graph)
    assert circles == [["liftcli.a", "liftcli.b"]]
    assert _said(graph, circles) == (
        "2 modules: liftcli.a, liftcli.b\n    liftcli.a -> liftcli.b\n    liftcli.b -> liftcli.a"
    )


@pytest.mark.slow
def test_the_papers_model_is_one_package_below_everything() -> None:
    """liftcli.mechanics (body, statics, compensation, trajectory, plausibility) imports only
    itself and the leaf modules (errors, defaults, numbers, the robot's configuration, the
    profile): never the planner, the force model, the robot, sessions, recordings or the CLI."""
    leaves = {
        "liftcli.errors",
        "liftcli.defaults",
        "liftcli.numbers",
        "liftcli.robotconfig",
        "liftcli.profiles",
    }
    graph = _module_imports()
    model = {m for m in graph if m.startswith("liftcli.mechanics")}
    assert {m.rsplit(".", 1)[1] for m in model} >= {
        "body",
        "statics",
        "compensation",
        "trajectory",
        "plausibility",
    }
    for m in sorted(model):
        outside = graph[m] - model - leaves - {"liftcli"}
        assert not outside, f"{m} imports {sorted(outside)}"
    for leaf in leaves:  # and the leaves do not reach back into the model
        assert not (graph[leaf] & model), leaf


def test_the_sessions_cycle_never_asks_which_clock_it_has() -> None:
    """Issue 20: the cycle is written once, with two drivers. Outside the one function that
    picks a speed's driver, runner.py names no driver class and reads no clock's kind to
    branch on it; what real time needs (the memory lock, the scheduler, the collector, the
    display's room, the wall stamp, a wait without the loop) is the clock's to say."""
    # the loop and the phases it drives
    cycle = (
        *("runner.py", "cycle.py", "display.py", "end.py"),
        *("approach.py", "go.py", "hold.py", "lift.py", "stop.py"),
    )
    trees = [ast.parse((PACKAGE / "session" / name).read_text()) for name in cycle]
    askings: list[str] = []
    for fn in (node for tree in trees for node in ast.walk(tree)):
        if not isinstance(fn, ast.FunctionDef) or fn.name == "_clock_for":
            continue
        for node in ast.walk(fn):
            if isinstance(node, ast.Name) and node.id in {"SimulatedClock", "RealtimeClock"}:
                askings.append(f"{fn.name}: names {node.id}")
            if (
                isinstance(node, ast.Attribute)
                and node.attr == "simulated"
                and "clock" in ast.unparse(node.value)
            ):
                askings.append(f"{fn.name}: reads {ast.unparse(node.value)}.simulated")
            # run_session checks a given clock against the speed asked; nothing else branches
            if (
                isinstance(node, ast.If | ast.IfExp)
                and "clock.kind" in ast.unparse(node.test)
                and fn.name != "run_session"
            ):
                askings.append(f"{fn.name}: branches on the clock's kind")
    assert askings == []


def test_every_phase_runs_on_the_one_cycle() -> None:
    """Issue 22: the cycle (sense, judge, command, record) is written once, in cycle.py, and
    every phase runs on it: the approach, the go's wait, leaning on, the lift, sitting back and
    the protective stop. Outside cycle.py no session module waits for a slot, reads a state
    into the recording or gives a setpoint, and none loops on its own; the one exception is the
    emergency stop, which runs when the loop itself has failed and records nothing."""
    cycle_steps = {"wait", "read", "command"}
    found: list[str] = []
    loop_and_phases = ("runner", "display", "end", "approach", "go", "hold", "lift", "stop")
    for path in (PACKAGE / "session" / f"{name}.py" for name in loop_and_phases):
        tree = ast.parse(path.read_text())
        for fn in (n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)):
            if fn.name == "emergency":
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.While):
                    found.append(f"{path.name}: {fn.name} loops on its own")
                if (
                    isinstance(node, ast.Call)
                    and isinstance(node.func, ast.Attribute)
                    and node.func.attr in cycle_steps
                    and "loop" in ast.unparse(node.func.value)
                ):
                    found.append(f"{path.name}: {fn.name} calls {ast.unparse(node.func)}")
    assert found == []
    phases = {"Approach", "_Waiting", "_Held", "Lift", "_Stopping"}
    import liftcli.session.approach
    import liftcli.session.go
    import liftcli.session.hold
    import liftcli.session.lift
    import liftcli.session.stop
    from liftcli.session.cycle import Phase

    modules = (
        liftcli.session.approach,
        liftcli.session.go,
        liftcli.session.hold,
        liftcli.session.lift,
        liftcli.session.stop,
    )
    subclasses = {
        name
        for m in modules
        for name, obj in vars(m).items()
        if isinstance(obj, type) and issubclass(obj, Phase) and obj is not Phase
    }
    assert subclasses == phases


@pytest.mark.slow  # a whole session
def test_a_third_clock_driver_runs_a_whole_session(tmp_path: Path) -> None:
    """Anything that meets SessionClock drives the same cycle: a simulated clock that counts
    its waits runs a mock lift to completion, and every wait went through it."""
    from liftcli.session.clock import SimulatedClock
    from liftcli.session.request import SessionRequest
    from liftcli.session.runner import run_session
    from liftcli.session.vocabulary import Outcome, Speed

    class Counting(SimulatedClock):
        waits = 0

        def wait_until_ns(self, deadline_ns: int) -> None:
            self.waits += 1
            super().wait_until_ns(deadline_ns)

    clock = Counting()
    profiles = Path(__file__).resolve().parents[1] / "profiles"
    req = SessionRequest(
        "demo", profiles_folder=profiles, speed=Speed.MAX, rate_hz=25.0, out=tmp_path / "l.mcap"
    )
    result = run_session(req, clock=clock)
    assert result.outcome == Outcome.COMPLETED
    assert result.stats.clock == "simulated"
    assert clock.waits >= result.stats.cycles


@pytest.mark.slow
def test_the_scene_types_are_a_leaf() -> None:
    """Issue 22: the viewers' scene types import nothing of liftcli but the model."""
    outside = {
        m
        for m in _module_imports()["liftcli.replay.scene_types"]
        if not m.startswith("liftcli.mechanics")
    }
    assert not outside, sorted(outside)
