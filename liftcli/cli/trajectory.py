"""``liftcli trajectory``: generate, preview and export lift trajectories."""

from __future__ import annotations

import math
import sys
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from liftcli.cli import flags
from liftcli.cli.common import (
    DurationOption,
    ForcesOption,
    ModelOption,
    PlotHeightOption,
    PlotWidthOption,
    ProfileIdArgument,
    ProfilesDirOption,
    RobotConfigOption,
    forces_choice,
    out_console,
    warn,
)
from liftcli.defaults import DEFAULT_RATE_HZ, PAPER_DURATION_S

if TYPE_CHECKING:
    from liftcli.pipeline import ForceSource, Plan

app = typer.Typer(help="Lift trajectories: generate, preview, export.", no_args_is_help=True)

RateOption = Annotated[float, typer.Option("--rate", help="Sample rate in Hz.")]
LowerOption = Annotated[
    bool,
    typer.Option(
        "--lower",
        help="The reverse transfer: from the saddle back down to the seat (C4 to C0).",
    ),
]
ReplaceOutOption = Annotated[bool, typer.Option("--force", help="Replace an existing --out file.")]


def _plan(
    profile_id: str,
    profiles_dir: Path | None,
    forces: str | None,
    robot_config: Path | None,
    duration: float,
    rate: float,
    model: Path | None = None,
    lower: bool = False,
) -> Plan:
    from liftcli.pipeline import plan

    forces_path, model_forces = forces_choice(forces)
    result = plan(
        profile_id,
        profiles_folder=profiles_dir,
        forces_path=forces_path,
        model_forces=model_forces,
        robot_config=robot_config,
        duration_s=duration,
        rate_hz=rate,
        model_path=model,
        lower=lower,
    )
    # Only what a technician should act on reaches stderr: the model's extrapolation and a
    # plan a session would refuse. Conditioning figures stay in the JSON.
    for message in result.warnings:
        warn(message)
    if not result.verdict.ok:
        warn(result.verdict.summary(flags.flag))
    return result


@app.command("generate", short_help="Compute a profile's lift and its verdict; export it.")
def generate(
    profile_id: ProfileIdArgument,
    forces: ForcesOption = None,
    duration: DurationOption = PAPER_DURATION_S,
    rate: RateOption = DEFAULT_RATE_HZ,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Write .json or .csv here. Without it: JSON on stdout when piped or with "
            "--json, a short summary on a terminal.",
            show_default=False,
        ),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the JSON document on stdout.")
    ] = False,
    force: ReplaceOutOption = False,
    profiles_dir: ProfilesDirOption = None,
    robot_config: RobotConfigOption = None,
    model: ModelOption = None,
    lower: LowerOption = False,
) -> None:
    """Compute the lift trajectory for a profile; write it as JSON or CSV.

    The comfort forces come from --forces FILE, else from the person's personal forces (a
    tuning accepted with profile tune --accept), else from the force model (--model, or the
    one shipped with liftcli; --forces model asks for it). An existing --out file is replaced
    only with --force.
    """
    from liftcli import export

    if out is not None:
        # refuse a bad name before any work; a taken one is refused when written (atomically),
        # after any other problem with the input has been reported
        export.output_format(out)
    result = _plan(profile_id, profiles_dir, forces, robot_config, duration, rate, model, lower)
    in_range = result.source.in_training_range
    doc_args = (result.trajectory, result.samples, result.robot, rate, in_range, result.verdict)
    if out is None:
        if as_json or not sys.stdout.isatty():
            typer.echo(export.render_json(*doc_args, spell=flags.flag), nl=False)
        else:
            render_summary(result)
        return
    export.write_trajectory(out, *doc_args, force=force, spell=flags.flag)
    typer.echo(
        f"wrote {out} ({len(result.samples.t_s)} samples, {result.trajectory.duration_s:g} s)"
    )


class PreviewViewer(StrEnum):
    terminal = "terminal"
    rerun = "rerun"
    meshcat = "meshcat"


ViewerOption = Annotated[
    PreviewViewer,
    typer.Option(
        "--viewer",
        help="terminal: keyframe table and plot; rerun or meshcat: the 3-D figure of the "
        "person and the holder, animated, beside the curves.",
        case_sensitive=False,
    ),
]
SaveOption = Annotated[
    Path | None,
    typer.Option(
        "--out",
        "--save",
        help="With --viewer rerun or meshcat: write .rrd or a self-contained .html here "
        "instead of opening a viewer. --save is an alias.",
        show_default=False,
    ),
]


@app.command("preview", short_help="Keyframes and a plot of a lift, or a 3-D preview.")
def preview(
    profile_id: ProfileIdArgument,
    forces: ForcesOption = None,
    duration: DurationOption = PAPER_DURATION_S,
    profiles_dir: ProfilesDirOption = None,
    robot_config: RobotConfigOption = None,
    width: PlotWidthOption = 100,
    height: PlotHeightOption = 24,
    viewer: ViewerOption = PreviewViewer.terminal,
    out: SaveOption = None,
    force: ReplaceOutOption = False,
    lower: LowerOption = False,
) -> None:
    """A keyframe table and a terminal plot of x, y and alpha against time, or the planned
    lift in rerun or meshcat: the figure, the setpoints, the planned forces and the limits a
    session would get by default (chest: limit and floor; armpit: limit; foot forces: no
    limit).

    Without --out, the viewer opens on this machine and listens on 127.0.0.1 only; preview
    stays in the foreground until the viewer is closed or preview is stopped (Ctrl+C,
    SIGTERM, SIGHUP), then ends the viewer and exits 0. rerun needs a display: on a machine
    without one, write an .rrd with --out.
    """
    if viewer is PreviewViewer.terminal:
        if out is not None:
            raise typer.BadParameter("needs --viewer rerun or meshcat", param_hint="--out")
        result = _plan(
            profile_id, profiles_dir, forces, robot_config, duration, DEFAULT_RATE_HZ, None, lower
        )
        render_keyframes(result)
        typer.echo(render_plot(result, width, height))
        out_console().print(f"verdict: {result.verdict.summary(flags.flag)}")
        return
    from liftcli.cli.replay import show
    from liftcli.replay.views import check_save_path, preview_trajectory

    check_save_path(viewer.value, out, force=force)  # refuse a bad name before any work
    result = _plan(
        profile_id, profiles_dir, forces, robot_config, duration, DEFAULT_RATE_HZ, None, lower
    )
    show(lambda: preview_trajectory(result, viewer.value, out, force=force), live=out is None)


def render_summary(result: Plan) -> None:
    """What a terminal gets from ``generate`` without --out: the plan in a few lines."""
    traj, s = result.trajectory, result.samples
    render_keyframes(result)
    console = out_console()
    console.print(f"{len(s.t_s)} samples at {result.rate_hz:g} Hz over {traj.duration_s:g} s")
    console.print(f"verdict: {result.verdict.summary(flags.flag)}")
    console.print("write it with --out FILE.json or --out FILE.csv, or print the JSON with --json")


def render_keyframes(result: Plan) -> None:
    from rich.table import Table

    p = result.profile
    table = Table(
        pad_edge=False,
        title=f"{p.id}: {p.height_mm:.0f} mm, {p.weight_kg:g} kg, "
        f"{result.trajectory.duration_s:g} s "
        f"{'lowering' if result.trajectory.direction == 'lower' else 'lift'} "
        f"(forces: {_forces_shown(result.source)})",
        caption="raw: the statics model's posture before the time-varying compensation; "
        "λ, μ: the paper's compensation coefficients at the keyframe (docs/model.md)",
    )
    # headers on two lines, no wider than the numbers: the table fits 80 columns
    for name in ("", "t\n(s)", "x\n(mm)", "y\n(mm)", "α\n(°)", "x raw\n(mm)", "y raw\n(mm)",
                 "α raw\n(°)", "λ", "μ", "knee\n(°)"):  # fmt: skip
        table.add_column(name)
    for k in result.trajectory.keyframes:
        assert k.raw.calf_rad is not None
        table.add_row(
            f"C{k.posture}",
            f"{k.t_s:.1f}",
            f"{k.x_m * 1000:.0f}",
            f"{k.y_m * 1000:.0f}",
            f"{k.alpha_deg:.1f}",
            f"{k.raw.x_m * 1000:.0f}",
            f"{k.raw.y_m * 1000:.0f}",
            f"{k.raw.alpha_deg:.1f}",
            f"{k.compensation.lambda_:.3f}",
            f"{k.compensation.mu:.3f}",
            f"{math.degrees(k.raw.knee_flexion_rad):.0f}",
        )
    out_console().print(table)


def render_plot(result: Plan, width: int, height: int) -> str:
    from liftcli.cli.common import label_y_by_data, plotext_figure

    plt = plotext_figure()
    s = result.samples
    plt.plot_size(max(40, width), max(12, height))
    plt.theme("clear")
    plt.subplots(3, 1)
    rows: tuple[tuple[str, list[float]], ...] = (
        ("x (mm)", (s.position[:, 0] * 1000).tolist()),
        ("y (mm)", (s.position[:, 1] * 1000).tolist()),
        ("α (deg)", [math.degrees(a) for a in s.position[:, 2]]),
    )
    for row, (label, values) in enumerate(rows, start=1):
        plt.subplot(row, 1)
        plt.plot(s.t_s.tolist(), values, marker="braille")
        kt = [k.t_s for k in result.trajectory.keyframes]
        kv = [
            (k.x_m * 1000, k.y_m * 1000, k.alpha_deg)[row - 1] for k in result.trajectory.keyframes
        ]
        plt.scatter(kt, kv, marker="o")
        label_y_by_data(plt, values, 1 if row == 3 else 0)
        plt.title(label)  # above its plot: plotext's ylabel sits under the time axis
        if row == 3:
            plt.xlabel("t (s)")
    return plt.build()


def _forces_shown(source: ForceSource) -> str:
    """Where the forces came from, short enough for a table's title: a file by its name."""
    origin = str(source.origin)
    if origin.startswith("file:"):
        return f"file {Path(origin.removeprefix('file:')).name}"
    return str(source.shown)
