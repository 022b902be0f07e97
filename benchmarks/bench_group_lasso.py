"""GroupLassoLocalizer (validation-selected) against MultiTaskLassoCV, same path size.

Both fit the same l1/l2 problem (seed eq. (3.6)) with scikit-learn's multi-task
coordinate descent along a 100-penalty path; ours scores one held-out split
by position RMSE (the seed's protocol), MultiTaskLassoCV the same split by MSE.
The seed reports 2,061.7 s (indoor) and 1,861.8 s (outdoor) of Matlab training.

Run: ``python benchmarks/bench_group_lasso.py``
"""

import os
import platform

import numpy as np
from _timing import best_of
from sklearn.linear_model import MultiTaskLassoCV
from sklearn.model_selection import ShuffleSplit

from sklearn_predmodels.linear_model import GroupLassoLocalizer


def data(n, p, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, p))
    B = np.zeros((p, 2))
    B[: p // 4] = rng.normal(size=(p // 4, 2))
    return X, X @ B + 0.5 * rng.normal(size=(n, 2))


def main():
    print(f"{platform.platform()}, {os.cpu_count()} CPUs, load {os.getloadavg()}")
    print(
        f"{'case':<28}{'ours (s)':>10}{'MTLassoCV (s)':>15}{'ratio':>8}{'alpha ratio':>13}"
    )
    for name, n, p in (
        ("indoor-like 400 x 60", 400, 60),
        ("outdoor-like 600 x 200", 600, 200),
        ("large 5000 x 200", 5000, 200),
    ):
        X, Y = data(n, p)
        split = ShuffleSplit(1, test_size=0.25, random_state=0)
        ours_t, ours = best_of(
            lambda X=X, Y=Y, split=split: GroupLassoLocalizer(alphas=100, cv=split).fit(
                X, Y
            )
        )
        # MultiTaskLassoCV on the standardised problem, the same split
        Xs = (X - X.mean(0)) / X.std(0)
        Ys = (Y - Y.mean(0)) / Y.std(0)
        ref_t, ref = best_of(
            lambda Xs=Xs, Ys=Ys, split=split: MultiTaskLassoCV(
                alphas=100, cv=split
            ).fit(Xs, Ys)
        )
        print(
            f"{name:<28}{ours_t:>10.3f}{ref_t:>15.3f}{ours_t / ref_t:>8.2f}"
            f"{ours.alpha_ / ref.alpha_:>13.3f}"
        )
    print("seed (Matlab SOCP): 2061.7 s indoor, 1861.8 s outdoor training")


if __name__ == "__main__":
    main()
