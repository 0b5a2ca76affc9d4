"""Terminal output of a run: a progress bar on a terminal, one line a case elsewhere."""

from __future__ import annotations

from tqdm import tqdm

SUMMARY_METRICS = (("agreement", "agree"), ("acne_rate", "acne"),
                   ("peter_panning_rate", "p-pan"), ("light_leak_rate", "leak"),
                   ("aliasing_rate", "alias"))


def _pct(value) -> str:
    return "   -  " if value is None else f"{100.0 * value:6.2f}"


class RunProgress:
    """The ``progress`` callback of :func:`harness.runner.run`."""

    def __init__(self, stream):
        self.stream = stream
        self.tty = stream.isatty()
        self.bar = None

    def __call__(self, kind: str, payload) -> None:
        if kind == "reference":
            if self.tty:
                self.stream.write(f"tracing reference: {payload}\r")
                self.stream.flush()
            else:
                print(f"reference {payload}", file=self.stream, flush=True)
        elif kind == "plan":
            if self.tty:
                self.bar = tqdm(total=payload, unit="case", file=self.stream, leave=False)
        elif kind == "case":
            m = payload["metrics"]
            if self.bar is not None:
                self.bar.set_postfix_str(payload["id"], refresh=False)
                self.bar.update(1)
            else:
                print(f"case {payload['id']}  agreement {_pct(m.get('agreement'))} %  "
                      f"{payload['timing']['technique_gpu_ms']:.2f} ms", file=self.stream,
                      flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def varying_params(cases: list[dict]) -> dict[str, list[str]]:
    """Per technique, the parameters whose values differ between its cases in this run."""
    values: dict[str, dict[str, set]] = {}
    for c in cases:
        for k, v in c["params"].items():
            values.setdefault(c["technique"], {}).setdefault(k, set()).add(repr(v))
    return {t: [k for k, seen in params.items() if len(seen) > 1] for t, params in values.items()}


def case_label(case: dict, varying: dict[str, list[str]]) -> str:
    """``id`` plus the parameters that tell this case from its siblings."""
    keys = varying.get(case["technique"], [])
    if not keys:
        return case["id"]
    return f"{case['id']} " + ",".join(f"{k}={case['params'][k]}" for k in keys)


def summary_table(cases: list[dict]) -> str:
    """A fixed-width table: one row a case, rates in percent, GPU time in ms."""
    varying = varying_params(cases)
    labels = [case_label(c, varying) for c in cases]
    width = max([len(label) for label in labels] + [4])
    head = f"{'case':{width}s} {'scored':>8s} " + " ".join(f"{h:>6s}" for _, h in SUMMARY_METRICS)
    head += f" {'gpu ms':>8s}"
    rows = [head, "-" * len(head)]
    for c, label in zip(cases, labels):
        m = c["metrics"]
        cells = " ".join(_pct(m.get(k)) for k, _ in SUMMARY_METRICS)
        rows.append(f"{label:{width}s} {m.get('scored_pixels', 0):8d} {cells} "
                    f"{c['timing']['technique_gpu_ms']:8.2f}")
    rows.append("(rates in %; agree = share of scored pixels where technique and reference agree)")
    return "\n".join(rows)
