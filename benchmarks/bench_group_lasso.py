"""GroupLassoLocalizer (validation-selected) against MultiTaskLassoCV, same path size.

Both fit the same l1/l2 problem (the dissertation's eq. (3.6)) with scikit-learn's multi-task
coordinate descent along a 100-penalty path; ours scores one held-out split
by position RMSE (the dissertation's protocol), MultiTaskLassoCV the same split by MSE.
The dissertation reports 2,061.7 s (indoor) and 1,861.8 s (outdoor) of Matlab training.

Run: ``python benchmarks/bench_group_lasso.py [--write]``
"""

import numpy as np
from _timing import Report, best_of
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
    report = Report(
        "group_lasso",
        "GroupLassoLocalizer vs `MultiTaskLassoCV` (same path, same split)",
    )
    rows = []
    for name, n, p in (
        ("indoor-like", 400, 60),
        ("outdoor-like", 600, 200),
        ("large", 5000, 200),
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
        rows.append(
            [
                f"{name} {n} x {p}",
                f"{ours_t:.3f}",
                f"{ref_t:.3f}",
                f"{ours_t / ref_t:.2f}",
                f"{ours.alpha_ / ref.alpha_:.3f}",
            ]
        )
    report.table(
        [
            "problem (n x p, k = 2)",
            "ours [s]",
            "`MultiTaskLassoCV` [s]",
            "ours / theirs",
            "alpha ours / theirs",
        ],
        rows,
    )
    report.text(
        "Best of 3. Both run scikit-learn's multi-task coordinate descent along a "
        "100-penalty path; ours scores the held-out split by position RMSE (the dissertation's "
        "criterion), `MultiTaskLassoCV` by MSE on the standardised targets, hence slightly "
        "different penalties. Target: within 1.5x of `MultiTaskLassoCV`. The dissertation reports "
        "2,061.7 s (indoor) and 1,861.8 s (outdoor) of Matlab training."
    )
    report.finish()


if __name__ == "__main__":
    main()
