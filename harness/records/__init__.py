"""Records: what a run writes and reads back.

- :mod:`.results`: case identity, ``results.json`` and baseline files (reading with version
  checks, one atomic writer, output paths that never leave the run's folder);
- :mod:`.images`: EXR and PNG images, read with size checks and written atomically.
"""
