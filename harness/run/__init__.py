"""Running cases: the plan (:mod:`.suite`), one case's render, score and write
(:mod:`.case`), and where the work happens: this process or a process pool
(:mod:`.runner`), a Dask cluster (:mod:`.distributed`). Animated scenes' frames and
sequences (:mod:`.animation`); the reference oracle techniques may ask
(:mod:`.oracle`)."""
