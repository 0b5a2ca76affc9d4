"""Comparing runs: the regression gate against a baseline (:mod:`.gate`) and accuracy
against time (:mod:`.pareto`)."""
