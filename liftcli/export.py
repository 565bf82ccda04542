"""Trajectory export: CSV for the robot, JSON for people and tools. Degrees only here, at the edge.

CSV columns: ``t_s,x_m,y_m,alpha_deg,vx_m_s,vy_m_s,valpha_deg_s``, one row per sample.
JSON: ``profile``, ``forces``, ``keyframes``, ``samples`` (the CSV columns as arrays),
``warnings`` (the keyframes' findings: conditioning and plausibility), ``verdict`` (what a
session would do with this plan, :mod:`liftcli.verdict`), ``in_training_range`` (the force
model's extrapolation guard; null when the forces came from a file), and the parameters that
made it.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from liftcli import __version__, fileio
from liftcli.errors import InputError, Remedy, Spell
from liftcli.mechanics.trajectory import Samples, Trajectory
from liftcli.robotconfig import RobotConfig
from liftcli.verdict import Verdict

CSV_COLUMNS = ("t_s", "x_m", "y_m", "alpha_deg", "vx_m_s", "vy_m_s", "valpha_deg_s")
FORMAT_VERSION = 1
# A 10-minute lift at 500 Hz is some 300 000 rows of about 80 bytes (24 MB); a bigger file is
# refused before it is read.
MAX_TRAJECTORY_CSV_BYTES = 64 * 1024 * 1024


def sample_columns(samples: Samples) -> dict[str, np.ndarray]:
    pos, vel = samples.position, samples.velocity
    return {
        "t_s": samples.t_s,
        "x_m": pos[:, 0],
        "y_m": pos[:, 1],
        "alpha_deg": np.degrees(pos[:, 2]),
        "vx_m_s": vel[:, 0],
        "vy_m_s": vel[:, 1],
        "valpha_deg_s": np.degrees(vel[:, 2]),
    }


def render_csv(samples: Samples) -> str:
    cols = sample_columns(samples)
    table = np.column_stack([cols[c] for c in CSV_COLUMNS])
    buf = io.StringIO()
    buf.write(",".join(CSV_COLUMNS) + "\n")
    np.savetxt(buf, table, delimiter=",", fmt=["%.4f"] + ["%.9g"] * 6)
    return buf.getvalue()


def keyframe_dicts(traj: Trajectory) -> list[dict[str, Any]]:
    out = []
    for k in traj.keyframes:
        raw = k.raw
        assert raw.calf_rad is not None and raw.thigh_rad is not None
        out.append(
            {
                "posture": k.posture,
                "t_s": k.t_s,
                "x_m": k.x_m,
                "y_m": k.y_m,
                "alpha_deg": k.alpha_deg,
                "x_raw_m": raw.x_m,
                "y_raw_m": raw.y_m,
                "alpha_raw_deg": raw.alpha_deg,
                "lambda": k.compensation.lambda_,
                "mu": k.compensation.mu,
                "delta_deg": k.compensation.delta_deg,
                "calf_deg": math.degrees(raw.calf_rad),
                "thigh_deg": math.degrees(raw.thigh_rad),
                "knee_flexion_deg": math.degrees(raw.knee_flexion_rad),
                "hip_flexion_deg": math.degrees(raw.hip_flexion_rad),
                "sensitivity_per_1pct": {
                    s.force: {
                        "dx_mm": _finite_or_none(s.dx_m * 1000),
                        "dy_mm": _finite_or_none(s.dy_m * 1000),
                        "dalpha_deg": _finite_or_none(math.degrees(s.dalpha_rad)),
                    }
                    for s in k.sensitivity
                },
            }
        )
    return out


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None


def trajectory_document(
    traj: Trajectory,
    samples: Samples,
    robot: RobotConfig,
    rate_hz: float,
    in_training_range: bool | None = None,
    verdict: Verdict | None = None,
    spell: Spell | None = None,
) -> dict[str, Any]:
    """``in_training_range``: the force model's guard verdict; None for forces from a file.
    ``spell`` names the options in the verdict's advice (None: the core's plain words)."""
    return {
        "format": "liftcli-trajectory",
        "format_version": FORMAT_VERSION,
        "liftcli_version": __version__,
        "profile": traj.profile.to_dict(),
        "duration_s": traj.duration_s,
        "rate_hz": rate_hz,
        "robot": robot.to_dict(),
        "forces": [
            {
                "posture": i,
                "chest_n": f.chest_n,
                "armpit_n": f.armpit_n,
                "foot_x_n": f.foot_x_n,
                "foot_y_n": f.foot_y_n,
            }
            for i, f in enumerate(traj.forces)
        ],
        "keyframes": keyframe_dicts(traj),
        "samples": {name: col.tolist() for name, col in sample_columns(samples).items()},
        "warnings": [f.to_dict() for f in traj.findings],
        "verdict": None if verdict is None else _finite_tree(verdict.to_dict(spell)),
        "in_training_range": in_training_range,
    }


def _finite_tree(d: dict[str, Any]) -> dict[str, Any]:
    """JSON has no NaN: a forecast with no feasible sample says null."""
    return {k: _finite_or_none(v) if isinstance(v, float) else v for k, v in d.items()}


def render_json(
    traj: Trajectory,
    samples: Samples,
    robot: RobotConfig,
    rate_hz: float,
    in_training_range: bool | None = None,
    verdict: Verdict | None = None,
    spell: Spell | None = None,
) -> str:
    doc = trajectory_document(traj, samples, robot, rate_hz, in_training_range, verdict, spell)
    return json.dumps(doc, indent=1) + "\n"


def output_format(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise InputError(Remedy("out", path, "{option} {value}"), ": use a .json or .csv file name")
    return suffix[1:]


def write_trajectory(
    path: Path,
    traj: Trajectory,
    samples: Samples,
    robot: RobotConfig,
    rate_hz: float,
    in_training_range: bool | None = None,
    verdict: Verdict | None = None,
    *,
    force: bool = False,
    spell: Spell | None = None,
) -> None:
    """Write the export (``.json`` or ``.csv`` by the name), mode 0600 (it names the profile's
    body); an existing file is replaced only with ``force`` (:mod:`liftcli.fileio`)."""
    fmt = output_format(path)
    if fmt == "json":
        text = render_json(traj, samples, robot, rate_hz, in_training_range, verdict, spell)
    else:
        text = render_csv(samples)
    fileio.create_file(path, text, force=force, make_folder=True)


def read_trajectory_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a trajectory CSV back (for review and tests); columns as named in the header.

    Every malformed file (empty, header only, short rows, text in a number column) is an
    InputError; numpy's warnings become errors here so none reaches the user's terminal.
    """
    import warnings

    try:
        text = fileio.read_text_capped(path, MAX_TRAJECTORY_CSV_BYTES, "trajectory CSV")
    except fileio.FileAccessError as exc:
        raise InputError(f"{exc}; not a trajectory CSV") from None
    if not text.strip():
        raise InputError(f"{path}: empty file, not a trajectory CSV")
    first, _, rows = text.partition("\n")
    if tuple(first.strip().split(",")) != CSV_COLUMNS:
        raise InputError(f"{path}: header must be {','.join(CSV_COLUMNS)}")
    if not rows.strip():
        raise InputError(f"{path}: no samples after the header")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            data = np.loadtxt(io.StringIO(rows), delimiter=",", ndmin=2)
    except (ValueError, Warning) as exc:
        raise InputError(f"{path}: not a trajectory CSV ({exc})") from None
    if data.shape[1] != len(CSV_COLUMNS):
        raise InputError(
            f"{path}: rows must have {len(CSV_COLUMNS)} values ({','.join(CSV_COLUMNS)}),"
            f" found {data.shape[1]}"
        )
    return {name: data[:, i] for i, name in enumerate(CSV_COLUMNS)}
