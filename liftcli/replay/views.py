"""One entry point for the viewers: a scene to a file (``--save``) or to a live viewer."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from liftcli.errors import InputError
from liftcli.pipeline import Plan
from liftcli.replay.scene import Scene

VIEWERS = ("rerun", "meshcat")
SUFFIXES = {"rerun": (".rrd",), "meshcat": (".html", ".htm")}


@dataclass(frozen=True)
class Shown:
    """What a viewer did with a scene."""

    viewer: str
    frames: int
    duration_s: float
    path: Path | None = None  # the file written, with --save
    url: str | None = None  # the live viewer's address (meshcat)
    live: Any = None  # a meshcat LiveView to close when done; None otherwise
    notes: tuple[str, ...] = ()


def check_save_path(viewer: str, path: Path | None, *, force: bool = False) -> None:
    """Refuse a --save name the viewer cannot write, or an existing file without --force,
    before any work is done (the write itself checks again, atomically)."""
    if path is None:
        return
    if viewer not in VIEWERS:
        raise InputError(f"--save needs --viewer {' or '.join(VIEWERS)}")
    if path.suffix.lower() not in SUFFIXES[viewer]:
        raise InputError(
            f"--save {path}: the {viewer} viewer writes {' or '.join(SUFFIXES[viewer])} files"
        )
    if not path.parent.is_dir():
        raise InputError(f"--save {path}: folder {path.parent} does not exist")
    if path.is_dir():
        raise InputError(f"--save {path}: is a folder; give a file name")
    if not force and path.exists():
        from liftcli.fileio import OutputExistsError

        raise OutputExistsError(path)


def show_scene(
    scene: Scene, viewer: str, save: Path | None = None, *, force: bool = False
) -> Shown:
    """Write the scene to ``save`` headless (over an existing file only with ``force``), or
    open the viewer (rerun) / serve it (meshcat)."""
    check_save_path(viewer, save, force=force)
    fig = scene.figure
    n, duration = fig.n_frames, scene.duration_s
    if viewer == "rerun":
        from liftcli.replay import rerun_view

        if save is not None:
            path = rerun_view.save_rrd(scene, save, force=force)
            return Shown(viewer, n, duration, path=path, notes=fig.notes)
        rerun_view.show(scene)
        return Shown(viewer, n, duration, notes=fig.notes)
    if viewer == "meshcat":
        from liftcli.replay import meshcat_view

        if save is not None:
            path = meshcat_view.save_html(scene, save, force=force)
            return Shown(viewer, n, duration, path=path, notes=fig.notes)
        live = meshcat_view.serve(scene)
        return Shown(viewer, n, duration, url=live.url, live=live, notes=fig.notes)
    raise InputError(f"unknown viewer {viewer!r}: use {', '.join(VIEWERS)}")


def preview_trajectory(
    plan: Plan, viewer: str, save: Path | None = None, *, force: bool = False
) -> Shown:
    """``trajectory preview --viewer``: the planned lift's scene in a viewer."""
    from liftcli.replay.scene import trajectory_scene

    check_save_path(viewer, save, force=force)
    return show_scene(trajectory_scene(plan, plan.rate_hz), viewer, save, force=force)
