"""Lift sessions: the control loop (:mod:`.runner`), setpoints (:mod:`.controller`), the
safety monitor (:mod:`.safety`) and the clocks that pace them (:mod:`.clock`). No printing:
the runner reports to an observer the CLI supplies."""
