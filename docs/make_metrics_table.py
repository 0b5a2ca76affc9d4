"""Rewrite the generated metrics table of docs/metrics.md from harness/scoring/catalogue.py.

    python docs/make_metrics_table.py          # rewrites docs/metrics.md in place

``tests/test_catalogue.py`` fails while the committed page differs from what this writes.
"""

from pathlib import Path

from shadowproof.harness.scoring.catalogue import docs_with_table

DOC = Path(__file__).with_name("metrics.md")

if __name__ == "__main__":
    DOC.write_text(docs_with_table(DOC.read_text()), encoding="utf-8")
    print(f"wrote {DOC}")
