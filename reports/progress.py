"""The report's progress: a bar a stage on a terminal, nothing elsewhere."""

from __future__ import annotations

from tqdm import tqdm


class StageProgress:
    """The ``progress`` callback of a command that works in stages of counted steps (the
    report: ``reports.html.build_report``).

    Called as ``progress("stage", (name, total))`` when a stage starts and
    ``progress("step", label)`` after each of its steps. On a terminal each stage is a
    bar (``cases  12/45 fence/light0/vsm-3``), cleared when the stage ends; elsewhere it
    prints nothing, so that a command's output stays its closing line and a failure its
    one error line.
    """

    def __init__(self, stream):
        self.stream = stream
        self.tty = stream.isatty()
        self.bar = None

    def __call__(self, kind: str, payload) -> None:
        if kind == "stage":
            self.close()
            name, total = payload
            if self.tty:
                self.bar = tqdm(total=total, desc=name, file=self.stream, leave=False)
        elif kind == "step" and self.bar is not None:
            self.bar.set_postfix_str(str(payload), refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
