"""Replay and review: the 3-D figure, the rerun and meshcat adapters, the comfort review.

``figure`` and ``review`` need numpy only; ``rerun_view`` and ``meshcat_view`` import their
viewer inside the functions that use it (``pip install 'liftcli[viewer]'``).
"""
