"""Analyses over many renders: the feasible depth-bias window (:mod:`.bias`) and how cost
grows with size (:mod:`.scaling`)."""
