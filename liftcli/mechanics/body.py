"""Segment lengths, weights and centres of mass from height and weight (the paper's Table 1).

The person is four links in the sagittal plane: foot, calf, thigh-and-pelvis, torso (thorax,
abdomen, neck and head). The arms are left out, so the four weights sum to 0.904 G.

Decisions taken on Table 1 (``docs/model.md`` has the reasons and the tests that pin them):

* the second column printed ``b1`` is ``b2`` = 43 mm, the holder joint's offset normal to
  the torso (Eq. 5 uses ``b2``);
* ``l22`` = 0.21 l is the thigh-and-pelvis centre of mass measured from the hip, as Eq. 3
  prints it (a moment balance about the hip whose weight lever is ``l22 cos theta2``). Reading it
  from the knee, as segment tables would, bends the knees of Table 5's Subjects 1 and 2 backwards
  at every posture; that reading is kept only as a stated sensitivity
  (:data:`ANATOMICAL_THIGH_COM_FROM_HIP_RATIO`);
* the printed ``l12`` = 0.228 l cannot be a centre of mass on a 0.238 l calf, measured
  from either end; liftcli puts the calf's centre of mass at Dempster's ratio, 0.433 of the
  calf from the knee (:data:`CALF_COM_FROM_KNEE_RATIO`). This is the only place that holds it.
"""

from __future__ import annotations

from dataclasses import dataclass

GRAVITY_M_S2 = 9.81

# Table 1 (a): lengths as fractions of height.
TORSO_LENGTH_RATIO = 0.218  # l3
THIGH_LENGTH_RATIO = 0.32  # l2, thigh and pelvis
CALF_LENGTH_RATIO = 0.238  # l1
TORSO_COM_FROM_HIP_RATIO = 0.132  # l31
THIGH_COM_FROM_HIP_RATIO = 0.21  # l22, from the hip (Eq. 3's lever l22 cos theta2)
# The anatomical reading (l22 from the knee, so 0.32 - 0.21 = 0.11 l from the hip): not used by
# the model, only by the sensitivity test and docs/model.md section 2.
ANATOMICAL_THIGH_COM_FROM_HIP_RATIO = THIGH_LENGTH_RATIO - 0.21
PAPER_CALF_COM_RATIO = 0.228  # l12 as printed; not used, see module docstring
FOOT_COM_RATIO = 0.113  # l02
CHEST_CONTACT_FROM_HIP_RATIO = 0.212  # l_cs
HOLDER_ALONG_TORSO_FROM_TOP_M = 0.120  # b1
HOLDER_NORMAL_OFFSET_M = 0.043  # b2, printed as a second "b1"

# Decision: Dempster's calf centre of mass, 0.433 of the segment from its proximal (knee) end.
CALF_COM_FROM_KNEE_RATIO = 0.433

# Table 1 (b): weights as fractions of body weight.
TORSO_WEIGHT_RATIO = 0.403  # G3
THIGH_WEIGHT_RATIO = 0.383  # G2
CALF_WEIGHT_RATIO = 0.094  # G1
FOOT_WEIGHT_RATIO = 0.024  # G0
MODELLED_WEIGHT_RATIO = (
    TORSO_WEIGHT_RATIO + THIGH_WEIGHT_RATIO + CALF_WEIGHT_RATIO + FOOT_WEIGHT_RATIO
)  # 0.904: the arms are not modelled


@dataclass(frozen=True)
class Body:
    """One person's four-link model, SI units throughout."""

    height_m: float
    weight_kg: float
    calf_com_from_knee_ratio: float = CALF_COM_FROM_KNEE_RATIO
    # Fields only so that the sensitivity tests can move a centre of mass; nothing else sets them.
    thigh_com_from_hip_ratio: float = THIGH_COM_FROM_HIP_RATIO

    @property
    def weight_n(self) -> float:
        return self.weight_kg * GRAVITY_M_S2

    # Lengths (m).
    @property
    def calf_length_m(self) -> float:
        return CALF_LENGTH_RATIO * self.height_m

    @property
    def thigh_length_m(self) -> float:
        return THIGH_LENGTH_RATIO * self.height_m

    @property
    def torso_length_m(self) -> float:
        return TORSO_LENGTH_RATIO * self.height_m

    @property
    def calf_com_from_knee_m(self) -> float:
        return self.calf_com_from_knee_ratio * self.calf_length_m

    @property
    def thigh_com_from_hip_m(self) -> float:
        return self.thigh_com_from_hip_ratio * self.height_m

    @property
    def torso_com_from_hip_m(self) -> float:
        return TORSO_COM_FROM_HIP_RATIO * self.height_m

    @property
    def chest_contact_from_hip_m(self) -> float:
        return CHEST_CONTACT_FROM_HIP_RATIO * self.height_m

    @property
    def holder_along_torso_from_hip_m(self) -> float:
        """Distance along the torso from the hip to the foot of the holder joint's normal."""
        return self.torso_length_m - HOLDER_ALONG_TORSO_FROM_TOP_M

    @property
    def holder_normal_offset_m(self) -> float:
        return HOLDER_NORMAL_OFFSET_M

    # Weights (N).
    @property
    def foot_weight_n(self) -> float:
        return FOOT_WEIGHT_RATIO * self.weight_n

    @property
    def calf_weight_n(self) -> float:
        return CALF_WEIGHT_RATIO * self.weight_n

    @property
    def thigh_weight_n(self) -> float:
        return THIGH_WEIGHT_RATIO * self.weight_n

    @property
    def torso_weight_n(self) -> float:
        return TORSO_WEIGHT_RATIO * self.weight_n

    @property
    def modelled_weight_n(self) -> float:
        """The weight the four links carry: 0.904 G (the arms are ignored)."""
        return MODELLED_WEIGHT_RATIO * self.weight_n
