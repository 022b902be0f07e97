"""Demo: dynamic GP implicit surfaces of a growing AAA (seed ch. 4)."""

import time


def run(quick=True):
    """Fit DGPIS to a simulated patient and predict the held-out last scan.

    A parametric aorta whose bulge grows as the MASS model, with the scan
    times of the seed's patient P3 (Table 4.1); the last scan is held out.

    Returns
    -------
    results : dict
        ``hausdorff_dgpis_mm``, ``hausdorff_no_growth_mm`` (Appendix B eq.
        (6)), ``sigma_t_days``, ``true_diameter_mm``, ``variance_ratio_2y``
        (mean predictive variance 2 years ahead over that at the last scan),
        ``seconds``.
    """
    from ..datasets import make_aaa_scans
    from ..gaussian_process import DGPISRegressor
    from ..metrics import hausdorff_distance

    start = time.perf_counter()
    n_points, grid = (400, (14, 14, 36)) if quick else (2000, (24, 24, 60))
    data = make_aaa_scans(
        [0, 1.06, 2.07, 3.07, 3.54], n_points=n_points, resolution=2.0, random_state=0
    )
    last = len(data.times) - 1
    train = data.points[data.scan_index < last]
    test = data.points[data.scan_index == last, :3]
    model = DGPISRegressor(
        grid_shape=grid, n_subsample=200, max_points=400, max_iter=10, random_state=0
    ).fit(train)
    pred = model.predict_point_cloud(data.times[-1])
    h_dgpis = hausdorff_distance(pred, test)
    h_none = hausdorff_distance(data.points[data.scan_index == last - 1, :3], test)
    t_last = model.scan_times_[-1]
    ratio = (
        model.predict_field(t_last + 2.0)[1].mean()
        / model.predict_field(t_last)[1].mean()
    )
    results = {
        "hausdorff_dgpis_mm": float(h_dgpis),
        "hausdorff_no_growth_mm": float(h_none),
        "sigma_t_days": float(model.hyperparameters_[1] * 365.25),
        "true_diameter_mm": float(data.max_diameters[-1]),
        "variance_ratio_2y": float(ratio),
        "seconds": time.perf_counter() - start,
    }
    print(
        f"  AAA of {results['true_diameter_mm']:.1f} mm, last scan held out: Hausdorff "
        f"DGPIS {h_dgpis:.2f} mm, no-growth baseline {h_none:.2f} mm"
    )
    print(
        f"  sigma_t {results['sigma_t_days']:.0f} days; predictive variance 2 years "
        f"ahead x{ratio:.1f} (grows with the horizon, eq. (4.10))"
    )
    print(f"  {results['seconds']:.1f} s on a {grid} grid")
    return results
