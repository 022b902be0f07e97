"""WhiteningSVD against sklearn's PCA(whiten=True): same map, time ratio.

Run: python benchmarks/bench_whitening.py [--write]
"""

import numpy as np
from _timing import Report, best_of
from sklearn.decomposition import PCA

from sklearn_predmodels import WhiteningSVD


def main():
    report = Report("whitening", "WhiteningSVD vs `PCA(whiten=True)`")
    rng = np.random.default_rng(0)
    rows = []
    for n, m in [(100, 128), (207, 356), (2000, 356), (10000, 128)]:
        Y = rng.normal(size=(n, m)) @ rng.normal(size=(m, m))
        ours, _ = best_of(lambda Y=Y: WhiteningSVD().fit_transform(Y), repeat=5)
        anchor, _ = best_of(
            lambda Y=Y: PCA(whiten=True, svd_solver="full").fit_transform(Y), repeat=5
        )
        Z = WhiteningSVD().fit_transform(Y)
        k = Z.shape[1]
        Zp = PCA(whiten=True, svd_solver="full").fit_transform(Y)[:, :k]
        diff = np.max(np.abs(np.abs(Z) - np.abs(Zp)))
        rows.append(
            [
                f"{n} x {m}",
                f"{1e3 * ours:.2f}",
                f"{1e3 * anchor:.2f}",
                f"{anchor / ours:.2f}",
                f"{diff:.1e}",
            ]
        )
    report.table(
        [
            "n x m",
            "ours [ms]",
            'PCA `svd_solver="full"` [ms]',
            "PCA / ours",
            "max abs difference (up to sign)",
        ],
        rows,
    )
    report.text(
        "Best of 5 `fit_transform` calls each. Both are SciPy's `gesdd` on the centred "
        "data, so the ratio is about 1; no speed target is set for this estimator."
    )
    report.finish()


if __name__ == "__main__":
    main()
