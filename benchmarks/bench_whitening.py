"""WhiteningSVD against sklearn's PCA(whiten=True): same map, time ratio.

Run: python benchmarks/bench_whitening.py
"""

import os
import platform

import numpy as np
from _timing import best_of
from sklearn.decomposition import PCA

from sklearn_predmodels import WhiteningSVD


def main():
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores,"
        f" load {os.getloadavg()[0]:.2f}"
    )
    rng = np.random.default_rng(0)
    print(
        f"{'n x m':>12} {'ours [ms]':>10} {'PCA [ms]':>10} {'PCA/ours':>9} {'max |dZ|':>9}"
    )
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
        print(
            f"{n:>6} x {m:<4} {1e3 * ours:10.2f} {1e3 * anchor:10.2f} "
            f"{anchor / ours:9.2f} {diff:9.1e}"
        )


if __name__ == "__main__":
    main()
