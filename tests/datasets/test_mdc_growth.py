"""The growth-and-remodeling MDC simulator and the MDC augmentations (seed 5.1.2, 5.3.4).

Ground truths: the homeostatic state is an exact equilibrium of Laplace's law; the
integrator agrees with scipy's solve_ivp (Radau) on the same differential-algebraic
system solved with brentq; the damage profile is the literal seed eq. (5.1) for
alpha = 2; translations agree with numpy.interp.
"""

import numpy as np
import pytest
from scipy import integrate, optimize

from sklearn_predmodels.datasets import _gr_model as gr
from sklearn_predmodels.datasets import (
    elastin_damage,
    merge_second_peak,
    simulate_mdc_growth,
    translate_mdc,
)

TIMES = np.array([0.0, 2.0, 5.0, 10.0])


@pytest.fixture(scope="module")
def family():
    """One batch: k_d increasing, common width and centre."""
    k_d = np.array([0.0, 0.2, 0.4, 0.6, 0.8, 0.95])
    params = np.column_stack([k_d, np.full(6, 2.0), np.full(6, 11.0)])
    return params, simulate_mdc_growth(params, TIMES)


def test_shape_units_and_healthy_start(family):
    params, D = family
    assert D.shape == (6, 4, 221)
    np.testing.assert_array_equal(D[:, 0], 2.0)  # t = 0: healthy, 2 cm
    assert np.all(D >= 2.0 - 1e-12)
    assert 3.0 < D[-1, -1].max() < 8.0  # an aneurysm (> 3 cm) in cm, not metres


def test_no_damage_means_stable_diameter():
    D = simulate_mdc_growth([[0.0, 3.0, 11.0]], np.linspace(0, 30, 7))
    np.testing.assert_allclose(D, 2.0, rtol=0, atol=1e-12)
    # healthy far from the damage too: exactly without axial coupling, and within
    # 1e-4 cm 10 cm away with it (the bulge's influence spreads slowly)
    D = simulate_mdc_growth([[0.9, 1.0, 5.0]], [10.0], axial_coupling=False)
    np.testing.assert_allclose(D[0, 0, 150:], 2.0, atol=1e-12)
    D = simulate_mdc_growth([[0.9, 1.0, 5.0]], [10.0])
    np.testing.assert_allclose(D[0, 0, 150:], 2.0, atol=1e-4)


def test_homeostasis_is_an_exact_equilibrium():
    one = np.ones(3)
    value, slope = gr.load_ratio(one, one, one, one / gr.G_COLLAGEN)
    np.testing.assert_allclose(value, 1.0, rtol=1e-15)
    # a stable equilibrium: the wall stiffens faster than the pressure load grows
    assert np.all(slope > 2.0)
    rates = gr.collagen_rates(
        one, one, one / gr.G_COLLAGEN, turnover_time=0.2, k_sigma=0.2
    )
    np.testing.assert_allclose(rates, 0.0, atol=1e-15)
    flat = np.ones((2, 9))
    residual = gr.coupled_residual(flat, flat, flat, flat / gr.G_COLLAGEN, 0.1, 0.5)
    np.testing.assert_allclose(residual, 0.0, atol=1e-14)


def test_coupled_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    x = (
        1
        + 0.3 * np.exp(-(((np.arange(25) - 12) / 4.0) ** 2))[None, :]
        + 0.01 * rng.random((1, 25))
    )
    el, mu = 1 - 0.5 * rng.random((1, 25)), 1 + 0.1 * rng.random((1, 25))
    rho = np.full((1, 25), 1 / gr.G_COLLAGEN)
    args = (el, mu, rho, 0.1, 0.5)
    residual, (sub, diag, sup) = gr.coupled_residual(x, *args, jacobian=True)
    J = np.zeros((25, 25))
    for j in range(25):
        step = np.zeros_like(x)
        step[0, j] = 1e-6
        J[:, j] = (
            gr.coupled_residual(x + step, *args) - gr.coupled_residual(x - step, *args)
        )[0] / 2e-6
    scale = np.abs(J).max()
    np.testing.assert_allclose(np.diag(J), diag[0], atol=1e-7 * scale)
    np.testing.assert_allclose(np.diag(J, 1), sup[0, :-1], atol=1e-7 * scale)
    np.testing.assert_allclose(np.diag(J, -1), sub[0, 1:], atol=1e-7 * scale)


def test_more_damage_grows_faster(family):
    _, D = family
    peak = D.max(axis=-1)  # (sets, times)
    assert np.all(np.diff(peak[:, -1]) > 0.05)  # monotone in k_d at 10 years
    assert np.all(np.diff(peak[1:], axis=1) > 0)  # every damaged wall keeps dilating
    rate = (peak[:, -1] - peak[:, -2]) / 5.0
    assert np.all(np.diff(rate) > 0)


def test_peak_sits_at_mu_d():
    s = np.linspace(0, 22, 221)
    mus = np.array([4.0, 8.35, 11.0, 17.2])
    for alpha in (2, 4):
        params = np.column_stack([np.full(4, 0.8), np.full(4, 1.5), mus])
        D = simulate_mdc_growth(params, [8.0], alpha=alpha)
        peaks = s[D[:, 0].argmax(axis=1)]
        np.testing.assert_allclose(peaks, mus, atol=0.051)  # within half a site


def _half_widths(D):
    half = 2.0 + 0.5 * (D.max(axis=1) - 2.0)
    return (D > half[:, None]).sum(axis=1)


def test_wider_damage_wider_and_higher_enlargement():
    params = np.array([[0.8, 1.0, 11.0], [0.8, 3.0, 11.0]])
    D = simulate_mdc_growth(params, [8.0])[:, 0]
    widths = _half_widths(D)
    assert widths[1] > 1.5 * widths[0]
    # the meridional tension supports a narrow bulge: it grows less
    assert D[1].max() > D[0].max() + 0.2
    # without the coupling every site is a cylinder: the peak depends on k_d only
    D = simulate_mdc_growth(params, [8.0], axial_coupling=False)[:, 0]
    assert _half_widths(D)[1] > 2.5 * _half_widths(D)[0]
    np.testing.assert_allclose(D[0].max(), D[1].max(), rtol=1e-12)


def test_axial_coupling_smooths_the_curve():
    params = np.array([[0.8, 1.0, 11.0]])
    coupled = simulate_mdc_growth(params, [8.0])[0, 0]
    local = simulate_mdc_growth(params, [8.0], axial_coupling=False)[0, 0]
    curvature = lambda c: np.abs(np.diff(c, 2)).max()  # noqa: E731
    assert curvature(coupled) < 0.5 * curvature(local)


def test_alpha_4_is_flatter_topped():
    # the same half-width (2 cm): sigma_d**(2 / alpha), so sigma_d = 4 for alpha = 4
    D2 = simulate_mdc_growth([[0.8, 2.0, 11.0]], [8.0], alpha=2)[0, 0]
    D4 = simulate_mdc_growth([[0.8, 4.0, 11.0]], [8.0], alpha=4)[0, 0]
    near = slice(100, 121)  # +- 1 cm around the centre
    assert D4[near].min() > D2[near].min()


def test_damage_profile_is_seed_eq_5_1():
    s = np.linspace(0, 22, 221)
    k_d, sigma_d, mu_d = 0.7, 2.5, 9.0
    literal = k_d * np.exp(-((s - mu_d) ** 2) / (2 * sigma_d**2))
    np.testing.assert_allclose(
        elastin_damage(s, k_d, sigma_d, mu_d, 2), literal, rtol=1e-14
    )
    d4 = elastin_damage(s, k_d, sigma_d, mu_d, 4)
    # the seed's (5.1) literally: the exponent alpha on |s - mu_d|, sigma_d squared
    np.testing.assert_allclose(
        d4, k_d * np.exp(-((s - mu_d) ** 4) / (2 * sigma_d**2)), rtol=1e-12
    )
    np.testing.assert_allclose(
        elastin_damage(5.5, 0.5, 2.0, 11.0, alpha=4), 0.5 * np.exp(-(5.5**4) / 8)
    )


def test_vectorised_batch_equals_single_runs(family):
    params, D = family
    for i in (1, 4):
        single = simulate_mdc_growth(params[i], TIMES)
        assert single.shape == (4, 221)
        np.testing.assert_allclose(single, D[i], rtol=1e-12)


def test_unsorted_and_repeated_times():
    params = np.array([[0.6, 2.0, 11.0]])
    times = np.array([5.0, 1.0, 5.0, 0.0])
    D = simulate_mdc_growth(params, times)
    ref = simulate_mdc_growth(params, [0.0, 1.0, 5.0])
    np.testing.assert_allclose(D[0], ref[0][[2, 1, 2, 0]], rtol=1e-12)


def test_time_step_convergence():
    params = np.array([[0.9, 2.0, 11.0]])
    coarse = simulate_mdc_growth(params, [10.0])
    fine = simulate_mdc_growth(params, [10.0], dt=0.05)
    np.testing.assert_allclose(coarse, fine, rtol=1e-4)


def _oracle_site(damage, t_end, *, damage_time=5.0, turnover_time=0.2, k_sigma=0.1):
    """Independent integration of one site: solve_ivp (Radau) + brentq equilibrium."""

    def neo(lam):
        return lam**2 - lam**-2

    def col(lam):
        e = min(max(lam**2 - 1.0, 0.0), 6.0)  # brentq brackets wide: no overflow
        return e * np.exp(gr.C_COLLAGEN * e**2)

    def act(lam):
        q = (gr.LAM_ACTIVE_MAX - lam) / (gr.LAM_ACTIVE_MAX - gr.LAM_ACTIVE_MIN)
        return max(lam * (1 - q**2), 0.0)

    def radius(t, log_mu, log_rho):
        el = 1 - damage * (1 - np.exp(-t / damage_time))
        mu, rho = np.exp(log_mu), np.exp(log_rho)

        def f(x):
            load = (
                gr.PHI_ELASTIN * el * neo(gr.G_ELASTIN * x) / neo(gr.G_ELASTIN)
                + gr.PHI_MUSCLE
                * (
                    (1 - gr.ACTIVE_SHARE) * neo(gr.G_MUSCLE * x) / neo(gr.G_MUSCLE)
                    + gr.ACTIVE_SHARE * act(x) / act(1.0)
                )
                + gr.PHI_COLLAGEN * mu * col(x / rho) / col(gr.G_COLLAGEN)
            )
            return x**2 - load

        return optimize.brentq(f, 0.5, 20.0, xtol=1e-15, rtol=1e-15)

    def rhs(t, y):
        x = radius(t, *y)
        lam = x / np.exp(y[1])
        k_p = max(
            1 / turnover_time + k_sigma * (col(lam) / col(gr.G_COLLAGEN) - 1), 0.0
        )
        return [k_p - 1 / turnover_time, k_p * np.log(lam / gr.G_COLLAGEN)]

    y0 = [0.0, -np.log(gr.G_COLLAGEN)]
    sol = integrate.solve_ivp(
        rhs, (0, t_end), y0, method="Radau", rtol=1e-10, atol=1e-12
    )
    return 2.0 * radius(t_end, *sol.y[:, -1])


@pytest.mark.parametrize("k_d", [0.3, 0.85])
def test_integrator_matches_solve_ivp_oracle(k_d):
    D = simulate_mdc_growth([[k_d, 2.0, 11.0]], [6.0], dt=0.1, axial_coupling=False)
    np.testing.assert_allclose(D[0, 0].max(), _oracle_site(k_d, 6.0), rtol=1e-5)


def _load(x, el, mu, rho):
    """The documented constitutive sum, written independently (vectorised)."""
    neo = lambda lam: lam**2 - lam**-2  # noqa: E731

    def col(lam):
        e = np.clip(lam**2 - 1.0, 0.0, 6.0)
        return e * np.exp(gr.C_COLLAGEN * e**2)

    def act(lam):
        q = (gr.LAM_ACTIVE_MAX - lam) / (gr.LAM_ACTIVE_MAX - gr.LAM_ACTIVE_MIN)
        return np.maximum(lam * (1 - q**2), 0.0)

    return (
        gr.PHI_ELASTIN * el * neo(gr.G_ELASTIN * x) / neo(gr.G_ELASTIN)
        + gr.PHI_MUSCLE
        * (
            (1 - gr.ACTIVE_SHARE) * neo(gr.G_MUSCLE * x) / neo(gr.G_MUSCLE)
            + gr.ACTIVE_SHARE * act(x) / act(1.0)
        )
        + gr.PHI_COLLAGEN * mu * col(x / rho) / col(np.float64(gr.G_COLLAGEN))
    )


def test_coupled_integrator_matches_solve_ivp_oracle():
    """A short centerline: DOP853 on the collagen state, scipy root for the membrane."""
    n, length, f, t_end = 15, 4.0, 0.5, 4.0
    s = np.linspace(0, length, n)
    h = s[1] - s[0]  # r_h = 1 cm
    damage = elastin_damage(s, 0.8, 0.8, 2.0)

    def membrane(x, el, mu, rho):
        xp = np.r_[x[1], x, x[-2]]
        d1 = (xp[2:] - xp[:-2]) / (2 * h)
        d2 = (xp[2:] - 2 * x + xp[:-2]) / h**2
        q = np.sqrt(1 + d1**2)
        return _load(x, el, mu, rho) - x**2 * q - x * (x**2 / 2 + f) * d2 / q

    state = {"x": np.ones(n)}

    def radius(t, y):
        el = 1 - damage * (1 - np.exp(-t / 5.0))
        mu, rho = np.exp(y[:n]), np.exp(y[n:])
        sol = optimize.root(membrane, state["x"], args=(el, mu, rho), tol=1e-14)
        state["x"] = sol.x
        return sol.x

    def rhs(t, y):
        x = radius(t, y)
        lam = x / np.exp(y[n:])
        e = np.maximum(lam**2 - 1, 0)
        ratio = e * np.exp(gr.C_COLLAGEN * e**2) / _load_h_collagen()
        k_p = np.maximum(5.0 + 0.1 * (ratio - 1), 0.0)
        return np.r_[k_p - 5.0, k_p * np.log(lam / gr.G_COLLAGEN)]

    y0 = np.r_[np.zeros(n), np.full(n, -np.log(gr.G_COLLAGEN))]
    sol = integrate.solve_ivp(
        rhs, (0, t_end), y0, method="DOP853", rtol=1e-10, atol=1e-12
    )
    expected = 2 * radius(t_end, sol.y[:, -1])
    D = simulate_mdc_growth(
        [[0.8, 0.8, 2.0]], [t_end], n_sites=n, centerline_length=length, dt=0.05
    )
    np.testing.assert_allclose(D[0, 0], expected, rtol=1e-6)
    assert expected.max() > 2.1  # a real enlargement was compared


def _load_h_collagen():
    e = gr.G_COLLAGEN**2 - 1
    return e * np.exp(gr.C_COLLAGEN * e**2)


def test_runaway_growth_warns():
    with pytest.warns(RuntimeWarning, match="1 of 2 parameter sets dilate beyond"):
        D = simulate_mdc_growth([[1.0, 10.0, 11.0], [0.5, 2.0, 11.0]], [20.0])
    assert np.isfinite(D).all() and D[0].max() > 10.0 > D[1].max()


def test_verbose_logs_progress(caplog):
    import logging

    with caplog.at_level(logging.INFO, logger="sklearn_predmodels"):
        simulate_mdc_growth([[0.5, 2.0, 11.0]], [2.0], verbose=1)
    assert any("[simulate_mdc_growth]" in r.getMessage() for r in caplog.records)


def test_simulator_bad_input():
    with pytest.raises(ValueError, match=r"shape \(n_sets, 3\)"):
        simulate_mdc_growth(np.zeros((2, 2)), [1.0])
    with pytest.raises(ValueError, match="k_d"):
        simulate_mdc_growth([[1.5, 2.0, 11.0]], [1.0])
    with pytest.raises(ValueError, match="sigma_d"):
        simulate_mdc_growth([[0.5, 0.0, 11.0]], [1.0])
    with pytest.raises(ValueError, match="mu_d"):
        simulate_mdc_growth([[0.5, 2.0, 30.0]], [1.0])
    with pytest.raises(ValueError, match="non-negative"):
        simulate_mdc_growth([[0.5, 2.0, 11.0]], [-1.0])
    with pytest.raises(ValueError, match="n_sites"):
        simulate_mdc_growth([[0.5, 2.0, 11.0]], [1.0], n_sites=1)
    with pytest.raises(ValueError, match="dt"):
        simulate_mdc_growth([[0.5, 2.0, 11.0]], [1.0], dt=0)
    with pytest.raises(ValueError, match="axial_force"):
        simulate_mdc_growth([[0.5, 2.0, 11.0]], [1.0], axial_force=-1.0)
    with pytest.raises(TypeError, match="axial_coupling"):
        simulate_mdc_growth([[0.5, 2.0, 11.0]], [1.0], axial_coupling="yes")
    params = np.array([[0.5, 2.0, 11.0]])
    before = params.copy()
    simulate_mdc_growth(params, [1.0])
    np.testing.assert_array_equal(params, before)


# --------------------------------------------------------------------------- #
# augmentation (seed 5.3.4, Figure 5.3)                                        #
# --------------------------------------------------------------------------- #


def test_translate_matches_interp():
    rng = np.random.default_rng(0)
    curves = 2 + rng.random((3, 40))
    shifts = np.array([-3.0, 2.5, 7.25])
    out = translate_mdc(curves, shifts, offset=0.1)
    k = np.arange(40)
    for c, sft, o in zip(curves, shifts, out):
        np.testing.assert_allclose(o, np.interp(k - sft, k, c) + 0.1, rtol=1e-14)
    # integer shifts move values exactly, the uncovered end takes the edge value
    one = translate_mdc(curves[0], 5)
    np.testing.assert_array_equal(one[5:], curves[0][:-5])
    np.testing.assert_array_equal(one[:5], curves[0][0])
    assert translate_mdc(curves, 0.0).shape == curves.shape


def test_translation_truncates_the_start_of_a_simulated_curve():
    D = simulate_mdc_growth([[0.8, 2.0, 8.0]], [8.0])[0, 0]
    shifted = translate_mdc(D, -60)  # as if the first 6 cm were cut off
    assert shifted[0] > 2.05  # no longer starts at the healthy 2 cm
    assert shifted.argmax() == D.argmax() - 60


def test_merge_second_peak():
    D = simulate_mdc_growth(np.array([[0.8, 1.5, 6.0], [0.6, 1.5, 16.0]]), [8.0])[:, 0]
    merged = merge_second_peak(D[0], D[1])
    # the switch-over is where the curves cross, between the peaks (11 cm here)
    np.testing.assert_allclose(
        merged[:100], D[0][:100], rtol=1e-14
    )  # first part overlaps
    np.testing.assert_allclose(merged[121:], D[1][121:], rtol=1e-14)
    assert merged[60] == pytest.approx(D[0].max()) and merged[160] == pytest.approx(
        D[1].max()
    )
    assert np.max(np.abs(np.diff(merged))) <= np.max(np.abs(np.diff(D))) + 1e-12
    hard = merge_second_peak(D[0], D[1], blend=0, split=100)
    np.testing.assert_array_equal(hard, np.r_[D[0][:100], D[1][100:]])
    # a second peak made from the same curve by a shift
    again = merge_second_peak(D[0], D[0], shift=100)
    assert again[160] == pytest.approx(D[0].max())
    assert again[60] == pytest.approx(D[0].max())
    batch = merge_second_peak(np.stack([D[0], D[1]]), D[::-1])
    assert batch.shape == (2, 221)
    np.testing.assert_allclose(batch[0], merged, rtol=1e-14)


def test_merge_does_not_cut_an_enlargement():
    """The automatic switch-over keeps both peaks even when one is past the middle."""
    D = simulate_mdc_growth(np.array([[0.8, 2.0, 10.5], [0.6, 1.5, 18.0]]), [8.0])[:, 0]
    merged = merge_second_peak(D[0], D[1])
    assert merged.max() == pytest.approx(D[0].max())
    assert merged[180] == pytest.approx(D[1].max())
    assert np.max(np.abs(np.diff(merged))) <= np.max(np.abs(np.diff(D))) + 1e-12


def test_augmentation_bad_input():
    with pytest.raises(ValueError, match="same number of sites"):
        merge_second_peak(np.ones(10), np.ones(11))
    with pytest.raises(ValueError, match="split"):
        merge_second_peak(np.ones(10), np.ones(10), split=20)
    with pytest.raises(ValueError, match="blend"):
        merge_second_peak(np.ones(10), np.ones(10), blend=-1)
    with pytest.raises(ValueError, match="at least 2 sites"):
        translate_mdc(np.ones(1), 1)
    with pytest.raises(ValueError, match="finite"):
        translate_mdc(np.ones(5), np.nan)


def test_damage_profile_bad_width_or_exponent():
    s = np.linspace(0.0, 22.0, 5)
    with pytest.raises(ValueError, match="sigma_d must be positive"):
        elastin_damage(s, 0.5, 0.0, 11.0)
    with pytest.raises(ValueError, match="alpha must be a positive"):
        elastin_damage(s, 0.5, 2.0, 11.0, alpha=0)
    np.testing.assert_allclose(elastin_damage(11.0, 0.5, 2.0, 11.0), 0.5)


# ------------------------------------------------------- irregular schedules
def test_per_set_schedules_match_direct_integration():
    from sklearn_predmodels.datasets import make_scan_schedules

    params = np.array([[0.8, 2.0, 11.0], [0.6, 1.5, 10.0], [0.0, 2.0, 11.0]])
    times = make_scan_schedules(3, 5, start=[2.0, 4.0, 1.0], random_state=0)
    assert np.all(np.diff(times, axis=1) > 0) and times.max() < 14
    together = simulate_mdc_growth(params, times)
    assert together.shape == (3, 5, 221)
    for i in range(3):
        direct = simulate_mdc_growth(params[i], times[i])
        # the cubic spline through the dt = 0.25 states: within 2e-4 cm
        np.testing.assert_allclose(together[i], direct, atol=2e-4)
    np.testing.assert_array_equal(together[2], 2.0)
    with pytest.raises(ValueError, match="schedules"):
        simulate_mdc_growth(params, times[:2])


def test_resample_mdc_times_is_exact_for_cubic_growth():
    from sklearn_predmodels.datasets import resample_mdc_times

    grid = np.linspace(0.0, 6.0, 13)
    rng = np.random.default_rng(0)
    a, b, c = rng.uniform(0.01, 0.3, size=(3, 4, 1, 1))  # one cubic per series
    offset = 0.1 * np.arange(5)  # per site

    def cubic(t):  # t of shape (4, n) -> (4, n, 5)
        t = t[..., None]
        return 2 + a * t + b * t**2 + c * t**3 + offset

    curves = cubic(np.broadcast_to(grid, (4, grid.size)))
    times = rng.uniform(0.0, 6.0, size=(4, 7))
    out = resample_mdc_times(curves, grid, times)
    # a not-a-knot cubic spline reproduces cubics exactly
    np.testing.assert_allclose(out, cubic(times), rtol=1e-12)
    with pytest.raises(ValueError, match="inside the grid"):
        resample_mdc_times(curves, grid, times + 10)
    with pytest.raises(ValueError, match="grid"):
        resample_mdc_times(curves, grid[::-1], times)
    with pytest.raises(ValueError, match="3-D"):
        resample_mdc_times(curves[0], grid, times)


def test_scan_intervals_follow_the_chichester_quantiles():
    from sklearn_predmodels.datasets import draw_scan_intervals, make_scan_schedules
    from sklearn_predmodels.datasets._scan_schedules import (
        CHICHESTER_INTERVAL_QUANTILES as Q,
    )

    gaps = draw_scan_intervals(200_000, random_state=0)
    probs = np.linspace(0, 1, Q.size)
    np.testing.assert_allclose(np.quantile(gaps, probs[1:-1]), Q[1:-1], atol=0.02)
    assert Q[0] <= gaps.min() and gaps.max() <= Q[-1]
    # same seed, same draws; schedules add the draws to the start
    times = make_scan_schedules(4, 6, start=1.5, random_state=3)
    again = make_scan_schedules(4, 6, start=1.5, random_state=3)
    np.testing.assert_array_equal(times, again)
    np.testing.assert_allclose(
        np.diff(times, axis=1).ravel(), draw_scan_intervals(20, random_state=3)
    )
    for bad, err in (
        (dict(n_series=0, n_scans=3), ValueError),
        (dict(n_series=2, n_scans=1.5), TypeError),
        (dict(n_series=2, n_scans=3, start=[1.0, 2.0, 3.0]), ValueError),
        (dict(n_series=2, n_scans=3, start=np.nan), ValueError),
    ):
        with pytest.raises(err):
            make_scan_schedules(**bad)


def test_chichester_quantiles_are_recomputed_from_the_trial():
    import pandas as pd
    from _paths import shared_data

    from sklearn_predmodels.datasets._scan_schedules import (
        CHICHESTER_INTERVAL_QUANTILES as Q,
    )

    frame = pd.read_csv(shared_data("aaa", "msm_aneur", "aneur.csv"))
    frame = frame[frame["diam"] > 0].sort_values(["ptnum", "age"], kind="stable")
    gaps = np.concatenate(
        [np.diff(g["age"].to_numpy()[1:]) for _, g in frame.groupby("ptnum")]
    )
    gaps = gaps[(gaps >= 0.1) & (gaps <= 5)]
    assert gaps.size == 2566
    np.testing.assert_allclose(
        np.quantile(gaps, np.linspace(0, 1, Q.size)), Q, atol=5e-4
    )
