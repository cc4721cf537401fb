"""What the A-against-B latency benches print last: p50 and p90 of each set-up and their ratios."""

import numpy as np


def quantile_summary(samples: dict[str, list[float]], base: str, other: str, scale: float = 1.0) -> dict:
    """``{base}_p50_ms``, ``{base}_p90_ms``, the same for ``other``, and ``p50_ratio`` /
    ``p90_ratio`` (other over base); ``scale`` turns the samples into milliseconds."""
    q = {name: np.percentile(samples[name], [50, 90]) * scale for name in (base, other)}
    out = {}
    for name in (base, other):
        out[f"{name}_p50_ms"], out[f"{name}_p90_ms"] = round(float(q[name][0]), 3), round(float(q[name][1]), 3)
    out["p50_ratio"] = round(float(q[other][0] / q[base][0]), 3)
    out["p90_ratio"] = round(float(q[other][1] / q[base][1]), 3)
    return out
