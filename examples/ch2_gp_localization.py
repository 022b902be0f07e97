"""Chapter 2: GP feature maps, maximum-likelihood localization and backward elimination.
=====================================================================================

Reproduces the experiment of the dissertation's section 2.4 (Tables 2.1-2.3, Figs. 2.5 and 2.7)
on simulated omnidirectional images from
:func:`sklearn_predmodels.datasets.make_panoramic_world`:

* Case 1: a regular lattice of sites in a 7 x 2.7 m room (the dissertation's 207 indoor
  sites), with exact and with noisy (0.3048 m) recorded positions;
* Case 2: a driven route (the outdoor vehicle), with the camera turning with the
  heading ("unfixed") or kept at a constant yaw ("fixed"), and the unfixed route
  again with noisy (0.3048 m) recorded positions.

For every feature family (FFT, histogram, steerable pyramid) the images are
whitened (the dissertation's eq. (2.1)), one GP per whitened feature is learned on the 50 %
learning set (Algorithm 1), features are eliminated backwards on the 25 %
validation set (2.12)-(2.14), and the test set (25 %) is localized by (2.11)
(Algorithm 2). The bag-of-words baseline of section 2.4.3 (visual-word
histograms, relabelling within a radius, k-nearest-neighbour classification,
error (2.15)) is run on the same splits.
"""

import os
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
from sklearn.model_selection import train_test_split
from sklearn.neighbors import KNeighborsClassifier

from sklearn_predmodels.datasets import make_panoramic_world
from sklearn_predmodels.decomposition import WhiteningSVD
from sklearn_predmodels.feature_extraction import PanoramaFeatures
from sklearn_predmodels.feature_selection import BackwardElimination
from sklearn_predmodels.gaussian_process import GPFieldLocalizer
from sklearn_predmodels.metrics import (
    compression_ratio,
    localization_rmse,
    max_position_error,
)
from sklearn_predmodels.plotting import EliminationPathDisplay, GPFieldDisplay

QUICK = os.environ.get("SKLEARN_PREDMODELS_QUICK") == "1"
FIGURE_DIR = Path(os.environ.get("SKLEARN_PREDMODELS_FIGURE_DIR", "figures"))

if QUICK:
    IMAGE_SIZE, GRID_SHAPE, N_STEPS, GRID_RES = 96, (10, 4), 60, 12
    FAMILIES = {"fft": {"n_fft": 8}, "hist": {"n_bins": 16}}
    ROUTE_FAMILIES = ("fft",)
    N_WORDS = (10,)
else:
    IMAGE_SIZE, GRID_SHAPE, N_STEPS, GRID_RES = 240, (23, 9), 300, 50
    FAMILIES = {"fft": {}, "hist": {}, "sp": {}}
    ROUTE_FAMILIES = ("fft", "hist", "sp")
    N_WORDS = (20, 50, 100)
ROUTE_ROOM = (12.0, 8.0)


def split_indices(n, random_state):
    """50 % learning, 25 % validation, 25 % test (dissertation section 2.4.1)."""
    idx = np.arange(n)
    learn, rest = train_test_split(idx, train_size=0.5, random_state=random_state)
    val, test = train_test_split(rest, train_size=0.5, random_state=random_state)
    return learn, val, test


def gp_case(world, family, options, splits, label):
    """One row of Tables 2.1-2.2."""
    learn, val, test = splits
    features = PanoramaFeatures(
        features=(family,),
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
        **options,
    ).fit_transform(world.images)
    S_rec, S_true = world.recorded_positions, world.positions
    whitening = WhiteningSVD().fit(features[learn])
    Z = whitening.transform(features)
    gp = GPFieldLocalizer(grid_resolution=GRID_RES)
    selector = BackwardElimination(gp).fit(
        Z[learn], S_rec[learn], X_val=Z[val], y_val=S_rec[val]
    )
    full = GPFieldLocalizer(grid_resolution=GRID_RES).fit(Z[learn], S_rec[learn])
    sel = selector.support_
    pred_all_val = full.predict(Z[val])
    pred_all_test = full.predict(Z[test])
    pred_be_val = selector.predict(Z[val])
    pred_be_test = selector.predict(Z[test])
    row = {
        "case": label,
        "total": Z.shape[1],
        "opt": int(sel.sum()),
        "ratio": compression_ratio(sel),
        "all_V": localization_rmse(S_true[val], pred_all_val),
        "all_T": localization_rmse(S_true[test], pred_all_test),
        "be_T": localization_rmse(S_true[test], pred_be_test),
        "be_V": localization_rmse(S_true[val], pred_be_val),
        "emax_T": max_position_error(S_true[test], pred_be_test),
        "bic_all": full.bic(Z[learn], S_rec[learn]),
        "bic_opt": selector.estimator_.bic(Z[learn][:, sel], S_rec[learn]),
        "path": selector.rmse_path_,
    }
    return row, full, selector, pred_be_test


def bow_case(world, splits, radius, random_state=0):
    """The bag-of-words baseline of the dissertation's section 2.4.3, error (2.15)."""
    learn, val, test = splits
    train = np.concatenate([learn, val])  # every non-test image
    S = world.positions
    best = None
    for n_words in N_WORDS:
        bow = PanoramaFeatures(
            features=("bow",),
            n_words=n_words,
            center=world.center,
            inner_radius=world.inner_radius,
            outer_radius=world.outer_radius,
            random_state=random_state,
        )
        H = bow.fit_transform(
            world.images
        )  # the dissertation clusters the whole data set
        # relabel: a non-test image takes the label of the nearest test point
        # within `radius`; the others are dropped (Fig. 2.6)
        dist = np.linalg.norm(S[train][:, None, :] - S[test][None, :, :], axis=2)
        nearest = np.argmin(dist, axis=1)
        keep = dist[np.arange(train.size), nearest] <= radius
        if keep.sum() < 2:
            continue
        knn = KNeighborsClassifier(n_neighbors=1).fit(H[train][keep], nearest[keep])
        label = knn.predict(H[test])
        accuracy = float(np.mean(label == np.arange(test.size)))
        errors = np.linalg.norm(S[test] - S[test][label], axis=1)  # (2.15)
        rmse = float(np.sqrt(np.mean(errors**2)))
        if best is None or accuracy > best[0]:
            best = (accuracy, rmse, n_words)
    return best


def print_table(title, rows):
    print(f"\n{title}")
    print(
        f"{'features':<16}{'total':>6}{'opt (ratio)':>14}{'All V':>8}{'All T':>8}"
        f"{'BE T':>8}{'BE V':>8}{'e_max T':>9}{'BIC all':>10}{'BIC opt':>10}"
    )
    for r in rows:
        print(
            f"{r['case']:<16}{r['total']:>6}{r['opt']:>7} ({r['ratio']:4.1f})"
            f"{r['all_V']:>8.3f}{r['all_T']:>8.3f}{r['be_T']:>8.3f}{r['be_V']:>8.3f}"
            f"{r['emax_T']:>9.3f}{r['bic_all'] / 1e3:>10.2f}{r['bic_opt'] / 1e3:>10.2f}"
        )
    print("(RMSE and e_max in metres against the true positions; BIC x 1e3)")


class RouteResults(NamedTuple):
    """Case 2: Table 2.2's rows, Table 2.3's entries and the data of the figures."""

    rows: list
    table3: dict
    route_figure: tuple
    maps_figure: tuple


def case1():
    """Table 2.1's rows: the lattice, exact and noisy positions."""
    rows1 = []
    for noisy in (False, True):
        world = make_panoramic_world(
            "grid",
            grid_shape=GRID_SHAPE,
            image_size=IMAGE_SIZE,
            position_noise=0.3048 if noisy else 0.0,
            random_state=0,
        )
        splits = split_indices(len(world.positions), random_state=0)
        for family, options in FAMILIES.items():
            label = family + (" (noisy)" if noisy else "")
            row, *_ = gp_case(world, family, options, splits, label)
            rows1.append(row)
    return rows1


def case2():
    """Table 2.2's rows and Table 2.3's entries: the route, two yaw settings."""
    rows2, table3 = [], {}
    route_figure = maps_figure = None
    # the dissertation's two yaw settings, plus the route with
    # noisy recorded positions (0.3048 m, as in Case 1)
    for yaw, noisy in (("heading", False), ("fixed", False), ("heading", True)):
        world = make_panoramic_world(
            "route",
            n_steps=N_STEPS,
            room_size=ROUTE_ROOM,
            image_size=IMAGE_SIZE,
            yaw=yaw,
            position_noise=0.3048 if noisy else 0.0,
            random_state=1,
        )
        splits = split_indices(len(world.positions), random_state=0)
        fixed = yaw == "fixed"
        for family in ROUTE_FAMILIES:
            if fixed and family == "hist":
                continue  # the histogram ignores the yaw (the dissertation skips it too)
            label = (
                family + (" (fixed)" if fixed else "") + (" (noisy)" if noisy else "")
            )
            row, full, selector, pred = gp_case(
                world, family, FAMILIES[family], splits, label
            )
            rows2.append(row)
            if noisy:
                continue  # Table 2.3 and the figures use exact positions
            table3[(family, fixed)] = row
            if not fixed and (route_figure is None or family == "hist"):
                route_figure = (world, splits, pred, family)  # Fig. 2.7: histogram
            if not fixed and family == "fft":
                maps_figure = (full, family, selector)  # Fig. 2.5: FFT
        if not noisy:
            table3[("bow", fixed)] = bow_case(
                world, splits, radius=0.1 * max(ROUTE_ROOM)
            )
    return RouteResults(rows2, table3, route_figure, maps_figure)


def print_table3(table3):
    """Table 2.3: the GP with the selected features against the bag of words."""
    print("\nTable 2.3: GP (selected features) vs bag of words, test RMSE [m]")
    print(
        f"{'features':<10}{'opt unfixed':>12}{'opt fixed':>10}{'GP unfixed':>12}{'GP fixed':>10}"
    )
    for family in ROUTE_FAMILIES:
        u, f = table3.get((family, False)), table3.get((family, True))
        print(
            f"{family:<10}{u['opt']:>12}{(f['opt'] if f else '-'):>10}"
            f"{u['be_T']:>12.3f}{(format(f['be_T'], '.3f') if f else '-'):>10}"
        )
    for fixed in (False, True):
        acc, rmse, n_words = table3[("bow", fixed)]
        print(
            f"BoW ({'fixed' if fixed else 'unfixed'}): RMSE {rmse:.3f} m, "
            f"{n_words} words, classification rate {acc:.0%}"
        )


def print_claims(rows1, rows2, table3):
    """Whether the dissertation's claims hold on the simulated data."""
    rows = rows1 + rows2
    kept = sum(r["be_V"] <= r["all_V"] + 1e-12 for r in rows)
    kept_test = sum(r["be_T"] <= 1.1 * r["all_T"] for r in rows)
    compressed = [r["ratio"] for r in rows]
    bic_better = sum(r["bic_opt"] < r["bic_all"] for r in rows)
    gp_best = min(table3[(f, False)]["be_T"] for f in ROUTE_FAMILIES)
    bow_rmse = table3[("bow", False)][1]
    print("\nDo the dissertation's claims hold on these data?")
    print(
        f"- selection keeps or lowers the validation RMSE: {kept}/{len(rows)} cases "
        f"(by construction of (2.14)), compression {min(compressed):.1f}x-"
        f"{max(compressed):.1f}x (dissertation: 1.2x-17x)"
    )
    print(f"- test RMSE within 10 % of all features or better: {kept_test}/{len(rows)}")
    print(f"- BIC lower after selection: {bic_better}/{len(rows)} (dissertation: all)")
    print(
        f"- GP beats BoW (Case 2, unfixed): {gp_best:.3f} m vs {bow_rmse:.3f} m -> "
        f"{'holds' if gp_best < bow_rmse else 'does not hold'}"
    )
    # the dissertation: "For Case 1, the SP shows the lowest localization RMSE ... For
    # Case 2, the histogram" (selected features, exact positions, unfixed yaw)
    for case, case_rows, reported_best in (
        ("Case 1", rows1, "sp"),
        ("Case 2", rows2, "hist"),
    ):
        plain = {r["case"]: r["be_T"] for r in case_rows if r["case"] in FAMILIES}
        best = min(plain, key=plain.get)
        print(
            f"- lowest test RMSE in {case}: {best} ({plain[best]:.3f} m; dissertation: "
            f"{reported_best}) -> {'holds' if best == reported_best else 'does not hold'}"
        )
    for case, case_rows in (("Case 1", rows1), ("Case 2", rows2)):
        noisy_rmse = np.mean([r["be_T"] for r in case_rows if "noisy" in r["case"]])
        exact_rmse = np.mean(
            [
                r["be_T"]
                for r in case_rows
                if "noisy" not in r["case"] and "fixed" not in r["case"]
            ]
        )
        print(
            f"- noisy positions degrade {case}: {exact_rmse:.3f} m -> {noisy_rmse:.3f} m "
            f"({'holds' if noisy_rmse > exact_rmse else 'does not hold'})"
        )


def save_figures(maps_figure, route_figure):
    """Figs. 2.5 and 2.7 and the elimination path, saved under FIGURE_DIR."""
    try:
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover
        print("matplotlib missing: no figures")
    else:
        full, family, selector = maps_figure
        fig, axes = plt.subplots(3, 2, figsize=(9, 10), layout="constrained")
        for j in range(min(3, full.n_features_in_)):
            GPFieldDisplay.from_estimator(
                full, feature=j, grid_resolution=GRID_RES, ax=axes[j]
            )
        fig.suptitle(
            "Fig. 2.5: GP mean and std of the first three whitened features (Case 2)"
        )
        fig.savefig(FIGURE_DIR / "ch2_fig2_5_gp_maps.png", dpi=80)
        disp = EliminationPathDisplay.from_estimator(selector, name=f"{family}, Case 2")
        disp.figure_.savefig(FIGURE_DIR / "ch2_elimination_path.png", dpi=80)
        world, splits, pred, family = route_figure
        test = splits[2]
        order = np.argsort(world.times[test])
        fig, ax = plt.subplots(figsize=(7, 5))
        ax.plot(*world.positions.T, color="0.8", lw=1, label="route")
        ax.plot(*world.positions[test][order].T, "rD", ms=4, label="test path")
        ax.plot(*pred[order].T, "g.", ms=6, label=f"prediction ({family}, BE)")
        ax.set_aspect("equal")
        ax.legend()
        ax.set_title("Fig. 2.7: predicted test positions, Case 2")
        fig.savefig(FIGURE_DIR / "ch2_fig2_7_path.png", dpi=80)
        plt.close("all")
        print(f"\nfigures saved to {FIGURE_DIR}")


def main():
    start = time.perf_counter()
    FIGURE_DIR.mkdir(parents=True, exist_ok=True)
    # ---------------------------------------------------------------- Case 1
    rows1 = case1()
    print_table("Table 2.1: Case 1 (lattice, 7 x 2.7 m)", rows1)
    # ---------------------------------------------------------------- Case 2
    route = case2()
    print_table(
        f"Table 2.2: Case 2 (route, {ROUTE_ROOM[0]:g} x {ROUTE_ROOM[1]:g} m)",
        route.rows,
    )
    print_table3(route.table3)
    print_claims(rows1, route.rows, route.table3)
    save_figures(route.maps_figure, route.route_figure)
    print(f"total time {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
