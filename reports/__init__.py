"""HTML reports of a run, rendered only from its results.json and artifacts (reports.html)."""
