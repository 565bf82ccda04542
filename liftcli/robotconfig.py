"""The robot's geometry and axis limits: one documented configuration, overridable by TOML.

The defaults live in ``liftcli/data/robot.toml`` (read once, with comments explaining each
value). A user file overrides any subset of keys; unknown keys are refused so that a typo
never silently falls back to a default.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from liftcli.errors import ConfigError

AXES = ("x", "y", "alpha")
# No configuration may set a force ceiling above these: about the body weight of the heaviest
# accepted care-receiver (150 kg) on the chest, a third of it under the armpits.
HARD_CHEST_CEILING_N = 1500.0
HARD_ARMPIT_CEILING_N = 500.0


@dataclass(frozen=True)
class AxisLimits:
    """One axis: range, speed and acceleration limits, SI (m or rad)."""

    name: str
    min: float
    max: float
    max_speed: float
    max_accel: float
    unit: str  # "m" or "rad": what the SI values above are in

    def contains(self, value: float) -> bool:
        return self.min <= value <= self.max


@dataclass(frozen=True)
class ForceCeilings:
    """The most the holder may ever push: no comfort force, limit or flag goes above these."""

    chest_n: float = 600.0
    armpit_n: float = 200.0


@dataclass(frozen=True)
class HomePose:
    """Where the chest holder rests when the robot powers up: clear of the person."""

    x_m: float = 0.30
    y_m: float = 0.90
    alpha_rad: float = math.radians(30.0)

    def values(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.alpha_rad)


@dataclass(frozen=True)
class ApproachLimits:
    """The approach: a slow, limited move from wherever the holder is to the lift's start pose,
    ending with the chest in contact (``[approach]`` in ``liftcli/data/robot.toml``)."""

    max_speed_m_s: float = 0.08
    max_speed_rad_s: float = math.radians(8.0)
    max_accel_m_s2: float = 0.15
    max_accel_rad_s2: float = math.radians(15.0)
    standoff_m: float = 0.04
    contact_speed_m_s: float = 0.01
    overtravel_m: float = 0.015
    preload_n: float = 15.0
    preload_tolerance_n: float = 10.0
    max_chest_n: float = 60.0
    max_armpit_n: float = 40.0
    settle_s: float = 0.5

    @property
    def contact_floor_n(self) -> float:
        """Below this chest force a verified contact is lost: the preload less its tolerance
        (from the contact's check to the person leaning on, the go wait included)."""
        return self.preload_n - self.preload_tolerance_n


@dataclass(frozen=True)
class RobotConfig:
    name: str
    ankle_x_m: float
    ankle_y_m: float
    saddle_height_m: float
    x: AxisLimits
    y: AxisLimits
    alpha: AxisLimits
    ceilings: ForceCeilings = ForceCeilings()
    home: HomePose = HomePose()
    approach: ApproachLimits = ApproachLimits()

    def axis(self, name: str) -> AxisLimits:
        return {"x": self.x, "y": self.y, "alpha": self.alpha}[name]

    def to_dict(self) -> dict[str, Any]:
        """Edge units (m, deg), the same shape as the TOML file."""
        return {
            "name": self.name,
            "ankle": {"x_m": self.ankle_x_m, "y_m": self.ankle_y_m},
            "saddle": {"height_m": self.saddle_height_m},
            "safety": {
                "chest_ceiling_n": self.ceilings.chest_n,
                "armpit_ceiling_n": self.ceilings.armpit_n,
            },
            "axes": {
                "x": _linear_axis_dict(self.x),
                "y": _linear_axis_dict(self.y),
                "alpha": {
                    "min_deg": math.degrees(self.alpha.min),
                    "max_deg": math.degrees(self.alpha.max),
                    "max_speed_deg_s": math.degrees(self.alpha.max_speed),
                    "max_accel_deg_s2": math.degrees(self.alpha.max_accel),
                },
            },
        }


def _linear_axis_dict(axis: AxisLimits) -> dict[str, float]:
    return {
        "min_m": axis.min,
        "max_m": axis.max,
        "max_speed_m_s": axis.max_speed,
        "max_accel_m_s2": axis.max_accel,
    }


def home_and_approach_dict(cfg: RobotConfig) -> dict[str, Any]:
    """``[home]`` and ``[approach]`` in edge units, the TOML's shape (kept out of
    :meth:`RobotConfig.to_dict`, the geometry a trajectory document carries)."""
    return {
        "home": {
            "x_m": cfg.home.x_m,
            "y_m": cfg.home.y_m,
            "alpha_deg": math.degrees(cfg.home.alpha_rad),
        },
        "approach": _approach_dict(cfg.approach),
    }


def _approach_dict(a: ApproachLimits) -> dict[str, float]:
    return {
        "max_speed_m_s": a.max_speed_m_s,
        "max_speed_deg_s": math.degrees(a.max_speed_rad_s),
        "max_accel_m_s2": a.max_accel_m_s2,
        "max_accel_deg_s2": math.degrees(a.max_accel_rad_s2),
        "standoff_m": a.standoff_m,
        "contact_speed_m_s": a.contact_speed_m_s,
        "overtravel_m": a.overtravel_m,
        "preload_n": a.preload_n,
        "preload_tolerance_n": a.preload_tolerance_n,
        "max_chest_n": a.max_chest_n,
        "max_armpit_n": a.max_armpit_n,
        "settle_s": a.settle_s,
    }


_APPROACH_KEYS = (
    "max_speed_m_s",
    "max_speed_deg_s",
    "max_accel_m_s2",
    "max_accel_deg_s2",
    "standoff_m",
    "contact_speed_m_s",
    "overtravel_m",
    "preload_n",
    "preload_tolerance_n",
    "max_chest_n",
    "max_armpit_n",
    "settle_s",
)

_SCHEMA: dict[str, Any] = {
    "name": str,
    "ankle": {"x_m": float, "y_m": float},
    "saddle": {"height_m": float},
    "safety": {"chest_ceiling_n": float, "armpit_ceiling_n": float},
    "home": {"x_m": float, "y_m": float, "alpha_deg": float},
    "approach": dict.fromkeys(_APPROACH_KEYS, float),
    "axes": {
        "x": {"min_m": float, "max_m": float, "max_speed_m_s": float, "max_accel_m_s2": float},
        "y": {"min_m": float, "max_m": float, "max_speed_m_s": float, "max_accel_m_s2": float},
        "alpha": {
            "min_deg": float,
            "max_deg": float,
            "max_speed_deg_s": float,
            "max_accel_deg_s2": float,
        },
    },
}


def _merge(
    base: dict[str, Any], override: dict[str, Any], schema: dict[str, Any], where: str
) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        path = f"{where}.{key}" if where else key
        if key not in schema:
            raise ConfigError(f"robot config: unknown key {path!r}")
        expected = schema[key]
        if isinstance(expected, dict):
            if not isinstance(value, dict):
                raise ConfigError(f"robot config: {path!r} must be a table")
            out[key] = _merge(base.get(key, {}), value, expected, path)
        elif expected is float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"robot config: {path!r} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(f"robot config: {path!r} must be finite, got {value!r}")
            out[key] = float(value)
        else:
            if not isinstance(value, expected):
                raise ConfigError(f"robot config: {path!r} must be a string, got {value!r}")
            out[key] = value
    return out


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"robot config {source}: not valid TOML ({exc})") from None
    except RecursionError:  # tomllib parses nested arrays and tables by recursion
        raise ConfigError(f"robot config {source}: not valid TOML (nested too deeply)") from None


def _default_dict() -> dict[str, Any]:
    text = resources.files("liftcli").joinpath("data/robot.toml").read_text(encoding="utf-8")
    return _read_toml(text, "(built-in)")


MAX_CONFIG_BYTES = 1 << 20  # a robot configuration is a few hundred bytes; refuse before reading


def load_robot_config(path: str | Path | None = None) -> RobotConfig:
    """The built-in configuration, with the keys of ``path`` (if given) laid over it."""
    data = _merge({}, _default_dict(), _SCHEMA, "")
    if path is not None:
        from liftcli.fileio import FileAccessError, read_text_capped

        p = Path(path)
        try:
            text = read_text_capped(p, MAX_CONFIG_BYTES, "robot configuration")
        except FileAccessError as exc:
            raise ConfigError(f"robot config: {exc}") from None
        data = _merge(data, _read_toml(text, str(p)), _SCHEMA, "")
    return _build(data)


def robot_config_from_dict(d: dict[str, Any]) -> RobotConfig:
    """The inverse of :meth:`RobotConfig.to_dict` (keys missing from ``d`` keep defaults)."""
    return _build(_merge(_merge({}, _default_dict(), _SCHEMA, ""), d, _SCHEMA, ""))


def _build(d: dict[str, Any]) -> RobotConfig:
    ax = d["axes"]
    axes = {
        "x": AxisLimits("x", **_lin(ax["x"]), unit="m"),
        "y": AxisLimits("y", **_lin(ax["y"]), unit="m"),
        "alpha": AxisLimits(
            "alpha",
            min=math.radians(ax["alpha"]["min_deg"]),
            max=math.radians(ax["alpha"]["max_deg"]),
            max_speed=math.radians(ax["alpha"]["max_speed_deg_s"]),
            max_accel=math.radians(ax["alpha"]["max_accel_deg_s2"]),
            unit="rad",
        ),
    }
    for axis in axes.values():
        if axis.min >= axis.max:
            raise ConfigError(f"robot config: axis {axis.name} has min >= max")
        if axis.max_speed <= 0 or axis.max_accel <= 0:
            raise ConfigError(f"robot config: axis {axis.name} needs positive speed and accel")
    safety = d["safety"]
    ceilings = ForceCeilings(safety["chest_ceiling_n"], safety["armpit_ceiling_n"])
    if not (
        0 < ceilings.chest_n <= HARD_CHEST_CEILING_N
        and 0 < ceilings.armpit_n <= HARD_ARMPIT_CEILING_N
    ):
        raise ConfigError(
            "robot config: safety ceilings must be positive and at most "
            f"{HARD_CHEST_CEILING_N:g} N (chest) and {HARD_ARMPIT_CEILING_N:g} N (armpit)"
        )
    home = HomePose(d["home"]["x_m"], d["home"]["y_m"], math.radians(d["home"]["alpha_deg"]))
    approach = _build_approach(d["approach"], ceilings)
    return RobotConfig(
        name=d["name"],
        ankle_x_m=d["ankle"]["x_m"],
        ankle_y_m=d["ankle"]["y_m"],
        saddle_height_m=d["saddle"]["height_m"],
        **axes,
        ceilings=ceilings,
        home=home,
        approach=approach,
    )


def _build_approach(a: dict[str, float], ceilings: ForceCeilings) -> ApproachLimits:
    limits = ApproachLimits(
        max_speed_m_s=a["max_speed_m_s"],
        max_speed_rad_s=math.radians(a["max_speed_deg_s"]),
        max_accel_m_s2=a["max_accel_m_s2"],
        max_accel_rad_s2=math.radians(a["max_accel_deg_s2"]),
        standoff_m=a["standoff_m"],
        contact_speed_m_s=a["contact_speed_m_s"],
        overtravel_m=a["overtravel_m"],
        preload_n=a["preload_n"],
        preload_tolerance_n=a["preload_tolerance_n"],
        max_chest_n=a["max_chest_n"],
        max_armpit_n=a["max_armpit_n"],
        settle_s=a["settle_s"],
    )
    for key in _APPROACH_KEYS:
        if a[key] <= 0:
            raise ConfigError(f"robot config: approach.{key} must be positive")
    if limits.preload_tolerance_n >= limits.preload_n:
        raise ConfigError("robot config: approach.preload_tolerance_n must be below preload_n")
    if not limits.preload_n + limits.preload_tolerance_n < limits.max_chest_n <= ceilings.chest_n:
        raise ConfigError(
            "robot config: approach.max_chest_n must lie above preload_n + preload_tolerance_n "
            "and at most the chest ceiling"
        )
    if limits.max_armpit_n > ceilings.armpit_n:
        raise ConfigError("robot config: approach.max_armpit_n must be at most the armpit ceiling")
    return limits


def _lin(a: dict[str, float]) -> dict[str, float]:
    return {
        "min": a["min_m"],
        "max": a["max_m"],
        "max_speed": a["max_speed_m_s"],
        "max_accel": a["max_accel_m_s2"],
    }
