"""Benchmark: TP-GMM EM time per iteration per point against scikit-learn's GMM EM.

Same run, same number of points, total dimension P * D (P = 2 frames, D = 4: the skim
T2 model), K = 6. Target: ours <= 1.5x scikit-learn's time per iteration per point.
"""

from __future__ import annotations

import json
import statistics
import time
import warnings

import numpy as np
from sklearn.mixture import GaussianMixture

from lfdpipe.models.tpgmm import TPGMM


def per_iteration(fn, n_iter: int, repeat: int = 5) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) / n_iter)
    return statistics.median(times)


def main() -> int:
    rng = np.random.default_rng(0)
    n, P, D, K, iters = 20_000, 2, 4, 6, 20
    t = np.linspace(0, 1, n)
    base = np.column_stack([t, np.sin(3 * t), np.cos(2 * t), t**2])
    X = np.stack([base + 0.05 * rng.normal(size=base.shape) for _ in range(P)], axis=1)
    ours = TPGMM(K, reg_covar=1e-6, max_iter=iters, tol=0.0)
    ref = GaussianMixture(
        K, covariance_type="full", max_iter=iters, tol=0.0, init_params="random", random_state=0
    )
    flat = X.reshape(n, P * D)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_ours = per_iteration(lambda: ours.fit(X), iters)
        t_ref = per_iteration(lambda: ref.fit(flat), iters)
    ratio = t_ours / t_ref
    print(
        json.dumps(
            {
                "benchmark": "tpgmm_em_vs_sklearn_gmm",
                "points": n,
                "frames": P,
                "dims": D,
                "components": K,
                "ours_us_per_iter_per_point": round(t_ours / n * 1e6, 4),
                "sklearn_us_per_iter_per_point": round(t_ref / n * 1e6, 4),
                "ratio": round(ratio, 2),
                "target_ratio": 1.5,
                "ok": ratio <= 1.5,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
