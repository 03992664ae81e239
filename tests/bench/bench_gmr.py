"""Benchmark: our GMR against the ``gmr`` package's ``predict``, measured in the same run.

The tunnel model's shape: K = 8 components over D = 6 ([flag, fd, ld, rd] -> [lsp, asp]).
Batch: 10^5 queries (target >= 5x faster). Single query, the closed-loop case (target
>= 20x faster). Reports the max abs difference of the predicted means.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from gmr import GMM

from lfdpipe.models.gmr import GMR


def median_time(fn: Callable[[], Any], repeat: int) -> float:
    fn()  # warm up (allocations, caches)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> int:
    rng = np.random.default_rng(0)
    k, d = 8, 6
    priors = rng.dirichlet(np.ones(k))
    means = rng.normal(size=(k, d))
    a = rng.normal(size=(k, d, d))
    covs = a @ np.transpose(a, (0, 2, 1)) + np.eye(d)
    i_in, i_out = np.arange(4), np.arange(4, 6)
    X = rng.normal(size=(100_000, 4))
    ours = GMR.from_gmm(priors, means, covs, i_in, i_out)
    ref = GMM(n_components=k, priors=priors, means=means, covariances=covs)
    diff = float(np.abs(ours.predict_mean(X) - ref.predict(i_in, X)).max())
    t_ours = median_time(lambda: ours.predict_mean(X), 7)
    t_ref = median_time(lambda: ref.predict(i_in, X), 3)
    x1 = X[:1]
    s_ours = median_time(lambda: [ours.predict_mean(x1) for _ in range(200)], 5) / 200
    s_ref = median_time(lambda: [ref.predict(i_in, x1) for _ in range(20)], 3) / 20
    print(
        json.dumps(
            {
                "benchmark": "gmr_vs_gmr_package",
                "batch_queries": len(X),
                "batch_ours_s": round(t_ours, 4),
                "batch_gmr_s": round(t_ref, 4),
                "batch_speedup": round(t_ref / t_ours, 2),
                "batch_target": 5.0,
                "single_ours_us": round(s_ours * 1e6, 1),
                "single_gmr_us": round(s_ref * 1e6, 1),
                "single_speedup": round(s_ref / s_ours, 1),
                "single_target": 20.0,
                "max_abs_diff": diff,
                "ok": t_ref / t_ours >= 5 and s_ref / s_ours >= 20 and diff < 1e-9,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
