"""Demo: GP feature maps, ML localization and backward elimination (dissertation ch. 2)."""

import time

import numpy as np


def run(quick=True):
    """Case 1 of the dissertation's section 2.4 (a lattice of sites) with histogram features, in seconds.

    Simulated donut images on a lattice in the 7 x 2.7 m room; histogram features
    whitened by (2.1); one GP per feature on a 50 % learning set (Algorithm 1);
    backward elimination on a 25 % validation set (2.12)-(2.14) without refits;
    the 25 % test set localized by (2.11) (Algorithm 2).

    Returns
    -------
    results : dict
        ``n_features``, ``n_selected``, ``compression_ratio``, ``rmse_all_test``,
        ``rmse_selected_test``, ``rmse_all_val``, ``rmse_selected_val``,
        ``e_max_test`` (metres), ``bic_all``, ``bic_selected``, ``seconds``.
    """
    from sklearn.model_selection import train_test_split

    from ..datasets import make_panoramic_world
    from ..decomposition import WhiteningSVD
    from ..feature_extraction import PanoramaFeatures
    from ..feature_selection import BackwardElimination
    from ..gaussian_process import GPFieldLocalizer
    from ..metrics import compression_ratio, localization_rmse, max_position_error

    grid_shape, size, n_bins, res = (
        ((14, 6), 120, 32, 25) if quick else ((23, 9), 240, 156, 50)
    )
    start = time.perf_counter()
    world = make_panoramic_world(
        "grid", grid_shape=grid_shape, image_size=size, random_state=0
    )
    F = PanoramaFeatures(
        ("hist",),
        n_bins=n_bins,
        center=world.center,
        inner_radius=world.inner_radius,
        outer_radius=world.outer_radius,
    ).fit_transform(world.images)
    S = world.positions
    idx = np.arange(len(S))
    learn, rest = train_test_split(idx, train_size=0.5, random_state=0)
    val, test = train_test_split(rest, train_size=0.5, random_state=0)
    Z = WhiteningSVD().fit(F[learn]).transform(F)
    full = GPFieldLocalizer(grid_resolution=res).fit(Z[learn], S[learn])
    selector = BackwardElimination(GPFieldLocalizer(grid_resolution=res)).fit(
        Z[learn], S[learn], X_val=Z[val], y_val=S[val]
    )
    sel = selector.support_
    results = {
        "n_features": int(Z.shape[1]),
        "n_selected": int(sel.sum()),
        "compression_ratio": compression_ratio(sel),
        "rmse_all_val": localization_rmse(S[val], full.predict(Z[val])),
        "rmse_selected_val": localization_rmse(S[val], selector.predict(Z[val])),
        "rmse_all_test": localization_rmse(S[test], full.predict(Z[test])),
        "rmse_selected_test": localization_rmse(S[test], selector.predict(Z[test])),
        "e_max_test": max_position_error(S[test], selector.predict(Z[test])),
        "bic_all": full.bic(Z[learn], S[learn]),
        "bic_selected": selector.estimator_.bic(Z[learn][:, sel], S[learn]),
    }
    results["seconds"] = time.perf_counter() - start
    print(
        f"  histogram features on {len(S)} lattice sites: {results['n_features']} whitened, "
        f"{results['n_selected']} selected ({results['compression_ratio']:.1f}x)"
    )
    print(
        f"  test RMSE all {results['rmse_all_test']:.3f} m, selected "
        f"{results['rmse_selected_test']:.3f} m (validation {results['rmse_all_val']:.3f}"
        f" -> {results['rmse_selected_val']:.3f} m); e_max {results['e_max_test']:.3f} m"
    )
    print(
        f"  BIC all {results['bic_all']:.0f}, selected {results['bic_selected']:.0f}; "
        f"{results['seconds']:.1f} s"
    )
    return results
