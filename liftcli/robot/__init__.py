"""Robots: one interface (:mod:`.interface`), the simulated robot (:mod:`.mock`) with its
care-receiver (:mod:`.person`) and injectable faults (:mod:`.faults`), chosen by
:mod:`.factory`."""
