"""PCMSurrogate against chaospy's fit_quadrature: same predictions, time ratio.

Order 8 in 3 inputs (the dissertation's 512 collocation runs), 221 outputs (one
maximum-diameter curve per run). Both build the tensor-product orthonormal basis
and the Gauss design; chaospy projects by quadrature (``fit_quadrature``), we
solve (5.11) axis by axis. At the Gauss design the two are the same expansion,
so predictions must agree to ~1e-8.

Part 2 (``--scale``): the least-squares fit with 8 inputs (order 3: 6,561 terms,
13,122 samples) by the blocked normal equations, against the previous solver
(LAPACK ``gelsd`` on the whole design) and chaospy's ``fit_regression`` (at 5
inputs: its tensor basis of 8 inputs cannot be evaluated in minutes); and the
peak memory (tracemalloc) of a collocation fit and a predict with 4^7 = 16,384
terms x 221 outputs, against the unblocked code of an earlier commit
(``--old REV``, read with ``git show``).

Run: python benchmarks/bench_pcm.py [--scale [--old REV]]
"""

import os
import platform
import sys
import time
import tracemalloc

import numpy as np
from _timing import best_of
from scipy import stats

from sklearn_predmodels.surrogate import PCMSurrogate

N_SITES = 221
ORDER = 8
N_PREDICT = 51_200


def curves(X, centred=False):
    """Smooth 221-output stand-in for the simulator: bumps of height k, width w, centre m.

    ``centred`` inputs (U(-1, 1), N(0, 1), Beta(2, 3)) are first mapped affinely
    to (k_d, sigma_d, mu_d)-like ranges.
    """
    s = np.linspace(0.0, 22.0, N_SITES)
    k, w, m = X[:, :1], X[:, 1:2], X[:, 2:3]
    if centred:
        k, w, m = 0.55 + 0.35 * k, 2.25 + 0.25 * w, 9.0 + 4.0 * m
    return 2.0 + 2.5 * k**2 * np.exp(-0.5 * ((s - m) / w) ** 2)


def cases():
    import chaospy

    yield (
        "centred: U, N, Beta",
        [stats.uniform(-1.0, 2.0), stats.norm(0.0, 1.0), stats.beta(2.0, 3.0)],
        [chaospy.Uniform(-1.0, 1.0), chaospy.Normal(0.0, 1.0), chaospy.Beta(2.0, 3.0)],
    )
    yield (
        "uniform x3",
        [stats.uniform(0.2, 0.7), stats.uniform(1.5, 1.5), stats.uniform(9.0, 4.0)],
        [
            chaospy.Uniform(0.2, 0.9),
            chaospy.Uniform(1.5, 3.0),
            chaospy.Uniform(9.0, 13.0),
        ],
    )
    yield (
        "uniform, beta, normal",
        [
            stats.uniform(0.2, 0.7),
            stats.beta(2.0, 3.0, loc=1.0, scale=3.0),
            stats.norm(11.0, 1.0),
        ],
        [
            chaospy.Uniform(0.2, 0.9),
            chaospy.Beta(2.0, 3.0, lower=1.0, upper=4.0),
            chaospy.Normal(11.0, 1.0),
        ],
    )


def chaospy_fit(cp_dists, centred):
    import chaospy

    q = chaospy.variable(3)
    e = [chaospy.generate_expansion(ORDER - 1, d, normed=True) for d in cp_dists]
    basis = chaospy.outer(
        chaospy.outer(e[0], e[1](q[1])).flatten(), e[2](q[2])
    ).flatten()
    nodes, weights = chaospy.generate_quadrature(
        ORDER - 1, chaospy.J(*cp_dists), rule="gaussian"
    )
    model = chaospy.fit_quadrature(basis, nodes, weights, curves(nodes.T, centred))
    return model


def ours_fit(dists, centred):
    pcm = PCMSurrogate(dists, order=ORDER)
    X = pcm.collocation_points()
    return pcm.fit(X, curves(X, centred))


def main():
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores,"
        f" load {os.getloadavg()[0]:.2f}"
    )
    try:
        import chaospy
    except ImportError:
        print("chaospy (bench extra) is not installed: nothing to compare against")
        return
    print(
        f"chaospy {chaospy.__version__}; order {ORDER}, 3 inputs ({ORDER**3} runs), {N_SITES} outputs"
    )
    rng = np.random.default_rng(0)
    header = (
        f"{'inputs':>22} {'fit ours':>9} {'fit cp':>8} {'ratio':>6} "
        f"{'pred ours':>10} {'pred cp':>8} {'ratio':>6} {'max |dy|':>9} "
        f"{'rmse ours':>9} {'rmse cp':>9}"
    )
    print(header)
    for name, dists, cp_dists in cases():
        centred = name.startswith("centred")
        t_fit, pcm = best_of(ours_fit, dists, centred)
        t_fit_cp, model = best_of(chaospy_fit, cp_dists, centred, repeat=1)
        X = np.column_stack([d.rvs(N_PREDICT, random_state=rng) for d in dists])
        t_pred, y_ours = best_of(pcm.predict, X)
        # chaospy evaluates every monomial for every output: time a tenth, scale up
        sub = X[: N_PREDICT // 10]
        t_pred_cp, y_cp = best_of(model, *sub.T, repeat=1)
        y_cp = y_cp.T
        t_pred_cp *= 10
        diff = float(np.max(np.abs(y_ours[: len(sub)] - y_cp)))
        # each surrogate against the function itself, at the same samples
        truth = curves(sub, centred)
        err_ours = float(np.sqrt(np.mean((y_ours[: len(sub)] - truth) ** 2)))
        err_cp = float(np.sqrt(np.mean((y_cp - truth) ** 2)))
        print(
            f"{name:>22} {t_fit:8.3f}s {t_fit_cp:7.2f}s {t_fit_cp / t_fit:5.0f}x "
            f"{t_pred:9.3f}s {t_pred_cp:7.2f}s {t_pred_cp / t_pred:5.0f}x {diff:9.1e} "
            f"{err_ours:9.1e} {err_cp:9.1e}"
        )
    print(
        f"(predict: {N_PREDICT:,} samples; chaospy timed on {N_PREDICT // 10:,} and scaled x10;"
        " targets: fit < 0.1 s, predict < 1 s, ratio >= 10x, |dy| <= 1e-8)"
    )
    print(
        "rmse: each surrogate against the function it approximates. chaospy stores the "
        "expansion in monomials, which loses digits when an input lies far from 0 "
        "(mu_d in [9, 13] cm at degree 7); we evaluate the three-term recurrence of the "
        "standardised input."
    )


def _peak(fn, *args):
    tracemalloc.start()
    try:
        start = time.perf_counter()
        out = fn(*args)
        return time.perf_counter() - start, tracemalloc.get_traced_memory()[1], out
    finally:
        tracemalloc.stop()


def _old_lstsq(X, Y, pcm):
    """The previous least-squares solver: gelsd on the whole design matrix."""
    from scipy import linalg

    from sklearn_predmodels.surrogate._pcm import design_matrix

    return linalg.lstsq(
        design_matrix(X, pcm.bases_, pcm.orders_), Y, lapack_driver="gelsd"
    )[0]


def scale():
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores,"
        f" load {os.getloadavg()[0]:.2f}"
    )
    rng = np.random.default_rng(0)
    _least_squares_table(rng)
    _memory_table(rng)


def _least_squares_table(rng):
    """Time the least-squares fit against gelsd and chaospy at 5 and 8 inputs."""
    import chaospy

    print("least squares (uniform inputs on [-1, 1], 2 samples per term, 2 outputs);")
    print("gelsd: the previous solver alone, on the bases of our fit")
    print(
        f"{'inputs':>6} {'terms':>6} {'samples':>8} {'ours':>8} {'gelsd':>8} {'chaospy':>8} {'max |dcoef|':>11}"
    )
    for d in (5, 8):
        order = 3
        n_terms = order**d
        X = rng.uniform(-1, 1, (2 * n_terms, d))
        Y = np.column_stack([np.sin(X.sum(axis=1)), np.prod(1 + 0.1 * X, axis=1)])
        pcm = PCMSurrogate([stats.uniform(-1, 2)] * d, order=order)
        t_ours, _ = best_of(pcm.fit, X, Y, repeat=1)
        print(f"       ours (whole fit, bases included): {t_ours:.2f} s", flush=True)
        t_old = time.perf_counter()
        old = _old_lstsq(X, Y, pcm)
        t_old = time.perf_counter() - t_old
        diff = float(np.max(np.abs(old - pcm.coef_)))
        t_cp = float("nan")
        if d <= 5:
            cp_dists = [chaospy.Uniform(-1, 1) for _ in range(d)]
            t_cp = time.perf_counter()
            expansion = chaospy.generate_expansion(
                order - 1, chaospy.J(*cp_dists), cross_truncation=float("inf")
            )
            chaospy.fit_regression(expansion, X.T, Y)
            t_cp = time.perf_counter() - t_cp
        print(
            f"{d:>6} {n_terms:>6} {2 * n_terms:>8} {t_ours:7.2f}s {t_old:7.2f}s {t_cp:7.2f}s {diff:11.1e}"
        )
        print(f"       load {os.getloadavg()[0]:.2f}")


def _previous_pcm(rev):
    """``PCMSurrogate`` of commit ``rev`` (read with ``git show``)."""
    import importlib.util
    import pathlib
    import subprocess

    source = subprocess.run(
        [
            "git",
            "show",
            f"{rev}:sklearn_predmodels/surrogate/_pcm.py",
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = (
        pathlib.Path(__file__).resolve().parents[1]
        / "sklearn_predmodels"
        / "surrogate"
        / "_pcm_old.py"
    )
    path.write_text(source)
    try:
        spec = importlib.util.spec_from_file_location(
            "sklearn_predmodels.surrogate._pcm_old", path
        )
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        path.unlink()
    return module.PCMSurrogate


def _memory_table(rng):
    """Peak memory of a collocation fit and a predict with 16,384 terms."""
    print(
        "memory: 4^7 = 16,384 terms x 221 outputs (Y: 29 MB), collocation fit, predict 5,000 rows"
    )
    dists = [stats.uniform(-1, 2)] * 7
    pcm = PCMSurrogate(dists, order=4)
    X = pcm.collocation_points()
    s = np.linspace(0, 1, N_SITES)
    Y = 1 + X[:, :1] * s + 0.5 * X[:, 1:2] * X[:, 6:7] ** 3 * s**2
    Xt = rng.uniform(-1, 1, (5000, 7))
    models = [("ours", PCMSurrogate)]
    if "--old" in sys.argv:
        models.append(
            ("previous", _previous_pcm(sys.argv[sys.argv.index("--old") + 1]))
        )
    for name, cls in models:
        model = cls(dists, order=4)
        t_fit, m_fit, _ = _peak(model.fit, X, Y)
        t_pred, m_pred, P = _peak(model.predict, Xt)
        print(
            f"  {name:>8}: fit {t_fit:6.2f}s peak {m_fit / 2**20:7.1f} MiB; "
            f"predict {t_pred:6.2f}s peak {m_pred / 2**20:7.1f} MiB (output {P.nbytes / 2**20:.1f} MiB)"
        )


if __name__ == "__main__":
    if "--scale" in sys.argv:
        scale()
    else:
        main()
