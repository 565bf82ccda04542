"""The paper's model: the four-link body (``body``), its statics (``statics``), the time-varying
compensation (``compensation``), the Hermite lift trajectory (``trajectory``) and the
plausibility of a posture (``plausibility``); numpy only, no I/O. ``docs/model.md`` gives every
equation as implemented and the paper's misprints.

Nothing is imported here, so that ``import liftcli.mechanics.x`` costs only ``x``.
"""
