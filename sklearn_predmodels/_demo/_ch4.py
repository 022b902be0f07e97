"""Demo: dynamic GP implicit surfaces of a growing AAA (dissertation chapter 4)."""

import time


def run(quick=True):
    """Fit DGPIS to a simulated patient and forecast the held-out last scan.

    A parametric aorta with the scan times of patient P7 of [1]_ (Table
    4.1) whose bulge grows fast (the MASS growth rate times 4: its radius
    grows about 4 mm over the year to the held-out scan), and the same
    patient with MASS growth. DGPIS is scored beside reusing the last scan
    (mean surface distance and Hausdorff distance, Appendix B eq. (6)).

    Returns
    -------
    results : dict
        Per case (``"fast"``, ``"mass"``): ``msd_dgpis_mm``, ``msd_last_mm``,
        ``hausdorff_dgpis_mm``, ``hausdorff_last_mm``, ``winner`` (by the mean
        surface distance), ``hausdorff_winner``; and
        ``sigma_t_days``, ``variance_ratio_2y`` (mean predictive variance 2
        years ahead over that at the last scan), ``seconds``.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    import numpy as np
    from threadpoolctl import threadpool_limits

    from ..datasets import make_aaa_scans
    from ..gaussian_process import DGPISRegressor
    from ..metrics import hausdorff_distance, mean_surface_distance

    start = time.perf_counter()
    n_points, grid = (1000, 24) if quick else (2000, 40)
    times = [0.0, 1.11, 2.15, 3.2]
    results = {}
    with threadpool_limits(limits=1, user_api="blas"):
        for case, scale in (("fast", 4.0), ("mass", 1.0)):
            data = make_aaa_scans(
                times, n_points=n_points, growth_scale=scale, random_state=3
            )
            last = len(times) - 1
            train = data.points[data.scan_index < last]
            test = data.points[data.scan_index == last, :3]
            prev = data.points[data.scan_index == last - 1, :3]
            model = DGPISRegressor(
                grid_shape=grid,
                max_points=min(n_points, 600),
                subsample=300,
                max_iter=10,
                random_state=0,
            ).fit(train)
            pred = model.predict_point_cloud(times[-1])
            r = {
                "msd_dgpis_mm": mean_surface_distance(pred, test),
                "msd_last_mm": mean_surface_distance(prev, test),
                "hausdorff_dgpis_mm": hausdorff_distance(pred, test),
                "hausdorff_last_mm": hausdorff_distance(prev, test),
                "growth_mm": (data.max_diameters[-1] - data.max_diameters[-2]) / 2,
            }
            r["winner"] = (
                "DGPIS" if r["msd_dgpis_mm"] < r["msd_last_mm"] else "last scan"
            )
            r["hausdorff_winner"] = (
                "DGPIS"
                if r["hausdorff_dgpis_mm"] < r["hausdorff_last_mm"]
                else "last scan"
            )
            results[case] = r
            print(
                f"  {case} growth (bulge +{r['growth_mm']:.1f} mm): mean surface distance "
                f"DGPIS {r['msd_dgpis_mm']:.2f} mm vs last scan {r['msd_last_mm']:.2f} mm "
                f"-> {r['winner']} wins; Hausdorff {r['hausdorff_dgpis_mm']:.2f} vs "
                f"{r['hausdorff_last_mm']:.2f} mm -> {r['hausdorff_winner']} wins"
            )
        t_last = model.scan_times_[-1]
        ratio = np.mean(
            model.predict_field(t_last + 2.0, return_std=True)[1] ** 2
        ) / np.mean(model.predict_field(t_last, return_std=True)[1] ** 2)
    results["sigma_t_days"] = float(model.hyperparameters_[1] * 365.25)
    results["variance_ratio_2y"] = float(ratio)
    results["seconds"] = time.perf_counter() - start
    print(
        f"  sigma_t {results['sigma_t_days']:.0f} days; predictive variance 2 years "
        f"ahead x{ratio:.1f} (grows with the horizon, eq. (4.10)); "
        f"{results['seconds']:.1f} s"
    )
    return results
