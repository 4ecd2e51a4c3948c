"""What the benchmark scripts share: averaging result rows into a summary, and printing it."""

from __future__ import annotations

import numpy as np


def summarise(rows: list[dict], by: dict[str, list], metrics: tuple[str, ...]) -> list[dict]:
    """Mean of each metric over the rows of every combination of the ``by`` values (a value
    ``"all"`` matches every row). Rows missing a metric (a baseline with no iterations)
    leave it out."""
    out = []
    keys = list(by)

    def combos(i):
        if i == len(keys):
            yield {}
            return
        for value in by[keys[i]]:
            for rest in combos(i + 1):
                yield {keys[i]: value, **rest}

    for combo in combos(0):
        sel = [r for r in rows if all(v == "all" or r[k] == v for k, v in combo.items())]
        if not sel:
            continue
        present = [m for m in metrics if all(m in r for r in sel)]
        out.append({**combo, "count": len(sel),
                    **{m: float(np.mean([r[m] for r in sel])) for m in present}})
    return out


def print_summary(summary: list[dict]) -> None:
    for s in summary:
        print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in s.items()))
