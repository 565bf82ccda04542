"""liftcli: comfortable lift trajectories for a piggyback patient-transfer robot."""

__version__ = "0.1.0"
