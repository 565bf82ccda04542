"""Draw a :class:`~liftcli.replay.scene.Scene` in rerun: an .rrd file, or a live viewer.

Layout (the default blueprint): the 3-D figure with the event log under it, then a column of
pose charts (x, y, alpha: setpoint against measured) and a column of force charts (chest,
armpit, foot x, foot y, each with its limit). One timeline, ``lift_time``.

Everything time-varying is sent in bulk with ``send_columns``, one call per entity:

* each part of the figure is static geometry in its own frame (``Capsules3D``, ``Boxes3D``,
  ``Ellipsoids3D``) under an animated ``Transform3D`` (translation and a rotation about z),
  which is far cheaper to write and to read back than re-sending the shapes every frame;
* the chest force is an ``Arrows3D`` column, its colour following the force;
* the charts are ``Scalars`` columns; the events a ``TextLog`` column.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from liftcli.errors import InputError, MissingDependencyError
from liftcli.replay.figure import Ball, Capsule, Part, Slab, quaternion_xyzw_about_z
from liftcli.replay.scene import FORCE_CHARTS, POSE_CHARTS, Scene

TIMELINE = "lift_time"
APPLICATION_ID = "liftcli"


def _rerun() -> Any:
    import sys

    quiet = "rerun" not in sys.modules and "RUST_LOG" not in os.environ
    if quiet:
        # rerun's native logger reads RUST_LOG once, at import, and would print its own lines
        # beside liftcli's one-line error (a full disk: three); set RUST_LOG to see them.
        os.environ["RUST_LOG"] = "off"
    try:
        import rerun as rr
    except ImportError:
        raise MissingDependencyError("rerun-sdk", "viewer") from None
    finally:
        if quiet:
            del os.environ["RUST_LOG"]  # the viewer rerun spawns logs as usual
    return rr


def blueprint(scene: Scene) -> Any:
    """The default layout: figure and events | pose charts | force charts."""
    import rerun.blueprint as rrb

    charts = {p.chart for p in scene.plots}
    pose = [
        rrb.TimeSeriesView(origin=f"/plots/{c}", name=title)
        for c, title in POSE_CHARTS.items()
        if c in charts
    ]
    forces = [
        rrb.TimeSeriesView(origin=f"/plots/{c}", name=title)
        for c, title in FORCE_CHARTS.items()
        if c in charts
    ]
    left = rrb.Vertical(
        rrb.Spatial3DView(origin="/figure", name="figure"),
        rrb.TextLogView(origin="/events", name="events"),
        row_shares=[4, 1],
    )
    columns = [left] + [rrb.Vertical(*views) for views in (pose, forces) if views]
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=[2] + [1] * (len(columns) - 1)),
        rrb.TimePanel(state="expanded"),
        collapse_panels=True,
    )


def _capsule_from_to(start: np.ndarray, end: np.ndarray) -> tuple[float, np.ndarray]:
    """Length and the quaternion (x, y, z, w) turning +z (a capsule's axis) onto end - start."""
    d = end - start
    length = float(np.linalg.norm(d))
    if length == 0.0:
        return 0.0, np.array([0.0, 0.0, 0.0, 1.0])
    d = d / length
    z = np.array([0.0, 0.0, 1.0])
    w = 1.0 + float(d @ z)
    if w < 1e-9:  # opposite to +z: half a turn about x
        return length, np.array([1.0, 0.0, 0.0, 0.0])
    q = np.array([*np.cross(z, d), w])
    return length, q / np.linalg.norm(q)


def _log_shapes(rec: Any, rr: Any, path: str, part: Part, t_s: np.ndarray) -> None:
    capsules = [s for s in part.shapes if isinstance(s, Capsule)]
    balls = [s for s in part.shapes if isinstance(s, Ball)]
    slabs = [s for s in part.shapes if isinstance(s, Slab)]
    if capsules:
        lengths, quats = [], []
        for c in capsules:
            length, q = _capsule_from_to(np.array(c.start_m), np.array(c.end_m))
            lengths.append(length)
            quats.append(q)
        rec.log(
            f"{path}/capsules",
            rr.Capsules3D(
                lengths=lengths,
                radii=[c.radius_m for c in capsules],
                translations=[c.start_m for c in capsules],
                quaternions=quats,
                colors=[c.rgb for c in capsules],
            ),
            static=True,
        )
    if slabs:
        rec.log(
            f"{path}/boxes",
            rr.Boxes3D(
                centers=[s.centre_m for s in slabs],
                half_sizes=[s.half_size_m for s in slabs],
                colors=[s.rgb for s in slabs],
                fill_mode="solid",
            ),
            static=True,
        )
    if balls and part.motion is not None and part.motion.visible is not None:
        # Shown only in some frames: one row per change, an empty batch while hidden.
        vis = part.motion.visible
        change = np.flatnonzero(np.concatenate([[True], vis[1:] != vis[:-1]]))
        shown = vis[change]
        k = int(shown.sum())
        b = balls[0]
        rec.send_columns(
            f"{path}/balls",
            indexes=[rr.TimeColumn(TIMELINE, duration=t_s[change])],
            columns=rr.Ellipsoids3D.columns(
                centers=np.tile(b.centre_m, (k, 1)),
                half_sizes=np.full((k, 3), b.radius_m),
                colors=np.tile(b.rgb, (k, 1)).astype(np.uint8),
            ).partition(shown.astype(np.int64)),
        )
    elif balls:
        rec.log(
            f"{path}/balls",
            rr.Ellipsoids3D(
                centers=[b.centre_m for b in balls],
                half_sizes=[(b.radius_m,) * 3 for b in balls],
                colors=[b.rgb for b in balls],
                fill_mode="solid",
            ),
            static=True,
        )


def log_scene(rec: Any, scene: Scene) -> None:
    """Send the whole scene to a recording stream, in bulk."""
    rr = _rerun()
    fig = scene.figure
    t = fig.t_s
    times = [rr.TimeColumn(TIMELINE, duration=t)]
    rec.send_recording_name(scene.title)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
    for part in fig.parts:
        path = f"figure/{part.path}"
        _log_shapes(rec, rr, path, part, t)
        m = part.motion
        if m is None:
            continue
        translation = np.column_stack([m.origin_m, np.zeros(len(t))])
        columns: dict[str, Any] = {
            "translation": translation,
            "quaternion": quaternion_xyzw_about_z(m.angle_rad),
        }
        if m.stretch is not None:
            ones = np.ones(len(t))
            columns["scale"] = np.column_stack([m.stretch, ones, ones])
        rec.send_columns(path, indexes=times, columns=rr.Transform3D.columns(**columns))
    arrow = fig.chest_force
    rec.send_columns(
        "figure/chest_force",
        indexes=times,
        columns=rr.Arrows3D.columns(
            origins=arrow.origin_m, vectors=arrow.vector_m, colors=arrow.rgb
        ),
    )
    for plot in scene.plots:
        path = f"plots/{plot.chart}/{plot.series}"
        rec.log(path, rr.SeriesLines(colors=[plot.rgb], names=[plot.series]), static=True)
        rec.send_columns(
            path,
            indexes=[rr.TimeColumn(TIMELINE, duration=plot.t_s)],
            columns=rr.Scalars.columns(scalars=plot.values),
        )
    if scene.events:
        rec.send_columns(
            "events",
            indexes=[rr.TimeColumn(TIMELINE, duration=[e.t_s for e in scene.events])],
            columns=rr.TextLog.columns(
                text=[e.text for e in scene.events], level=[e.level for e in scene.events]
            ),
        )


def save_rrd(scene: Scene, path: Path, *, force: bool = False) -> Path:
    """Write the scene to ``path`` (.rrd), headless; the file appears complete or not at all,
    and replaces an existing file only with ``force``.

    rerun opens and writes its file itself, so it writes to a temporary path in a private
    folder next to ``path``, which :func:`liftcli.fileio.reserved_path` then moves into place.
    """
    from liftcli import fileio

    rr = _rerun()
    if path.suffix.lower() != ".rrd":
        raise InputError(f"--save {path}: use a .rrd file name for the rerun viewer")
    if path.parent and not path.parent.is_dir():
        raise InputError(f"--save {path}: folder {path.parent} does not exist")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), send_properties=False)
    with fileio.reserved_path(path, force=force) as tmp:
        try:
            rec.save(tmp, default_blueprint=blueprint(scene))
            log_scene(rec, scene)
            rec.flush()
        except RuntimeError as exc:  # rerun's file writer stopped: a full disk, an I/O error
            raise fileio.FileAccessError(
                f"cannot write {path}: rerun could not write it ({exc}); free some space or "
                "choose another folder"
            ) from None
        finally:
            rec.disconnect()
        if not tmp.is_file():  # rerun reports a file it could not write only in its log
            raise fileio.FileAccessError(f"cannot write {path}: rerun did not write the file")
    return path


def show(scene: Scene) -> None:
    """Open the rerun viewer (a separate process) and stream the scene to it."""
    rr = _rerun()
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    rec.spawn(default_blueprint=blueprint(scene))
    log_scene(rec, scene)
    rec.flush()
