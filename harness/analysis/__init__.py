"""Analyses over many renders: the feasible depth-bias window (:mod:`.bias`, measured by
``bias --verify``'s sweep, :mod:`.bias_sweep`) and how cost grows with size
(:mod:`.scaling`)."""
