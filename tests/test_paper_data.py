"""The bundled copies of the paper's Tables 4 and 5 hold the published numbers."""

from __future__ import annotations

import math

from conftest import BUNDLED_PROFILES, EXAMPLES, SUBJECTS

from liftcli.forces.table import read_forces_csv
from liftcli.mechanics.body import Body
from liftcli.mechanics.statics import holder_pose_from_forces
from liftcli.profiles import load_profile


def test_table5_vertical_column() -> None:
    """Table 5's last column (printed "Foot in Horizontal" twice) is the vertical foot force.

    Read as the pedal's upward push, every keyframe has a holder angle and the sensed forces
    carry between half and all of the modelled weight (the hands carry the rest). The published
    numbers are kept, including Subject 1's chest force at posture 1, which equals its vertical
    foot force at posture 0 (possibly a copy error in the paper).
    """
    s1 = read_forces_csv(EXAMPLES / "forces" / "subject1.csv")
    assert s1[1].chest_n == s1[0].foot_y_n == 214.09
    assert s1[0].as_tuple() == (195.60, 18.06, 34.31, 214.09)
    for subject, (height_mm, weight_kg) in SUBJECTS.items():
        body = Body(height_mm / 1000, weight_kg)
        for f in read_forces_csv(EXAMPLES / "forces" / f"subject{subject}.csv"):
            pose = holder_pose_from_forces(body.height_m, weight_kg, f)
            carried = f.foot_y_n + f.chest_n * math.cos(pose.alpha_rad)
            carried += f.armpit_n * math.sin(pose.alpha_rad)
            assert 0.5 * body.modelled_weight_n < carried < body.modelled_weight_n


def test_table4_profiles_bundled() -> None:
    for subject, (height_mm, weight_kg) in SUBJECTS.items():
        profile = load_profile(f"subject{subject}", BUNDLED_PROFILES)
        assert profile.height_mm == height_mm
        assert profile.weight_kg == weight_kg
