"""Other renderers: a scene exported as glTF with its camera (:mod:`.export`) and an
outside render's images scored against the reference (:mod:`.external`)."""
