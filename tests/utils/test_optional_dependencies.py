"""The core install: every family without its extra imports and the core models run.

A subprocess blocks the optional packages (OpenCV, scikit-image, torch, skorch,
matplotlib, filterpy) at import; the core estimators must fit and predict, and
each function that needs a blocked package must raise an ImportError naming the
extra that installs it.
"""

import subprocess
import sys
import textwrap

CODE = textwrap.dedent(
    """
    import sys

    BLOCKED = ("cv2", "skimage", "torch", "skorch", "matplotlib", "filterpy")

    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"No module named {name!r} (blocked)")

    sys.meta_path.insert(0, Block())

    import numpy as np
    import sklearn_predmodels  # noqa: F401
    from sklearn_predmodels.datasets import make_aaa_scans, simulate_mdc_growth
    from sklearn_predmodels.decomposition import WhiteningSVD
    from sklearn_predmodels.feature_extraction import PanoramaFeatures
    from sklearn_predmodels.filtering import KalmanSmoother
    from sklearn_predmodels.gaussian_process import GPFieldLocalizer
    from sklearn_predmodels.linear_model import GroupLassoLocalizer, MixedEffectsGrowth
    from sklearn_predmodels.utils._test_common import get_spec

    for cls in (WhiteningSVD, KalmanSmoother, GPFieldLocalizer, GroupLassoLocalizer,
                MixedEffectsGrowth):
        spec = get_spec(cls)
        X, y = spec.make_data(0)
        model = cls(**spec.init_params).fit(X, y)
        out = model.transform(X) if hasattr(model, "transform") else model.predict(X)
        assert np.all(np.isfinite(out)), cls.__name__
    curves = simulate_mdc_growth([[0.5, 2.0, 11.0]], [0.0, 1.0], n_sites=21)
    assert np.all(np.isfinite(curves))

    def message(call):
        try:
            call()
        except ImportError as exc:
            return str(exc)
        raise AssertionError("no ImportError")

    images = np.zeros((2, 64, 64), dtype=np.uint8)
    print("VISION:", message(lambda: PanoramaFeatures(
        center=(32, 32), inner_radius=5, outer_radius=30).fit_transform(images)))
    print("AAA:", message(lambda: make_aaa_scans([0.0, 1.0], n_points=20)))
    for name in BLOCKED:
        assert name not in sys.modules, name
    print("CORE-OK")
    """
)


def test_core_install_runs_and_names_the_missing_extras():
    result = subprocess.run(
        [sys.executable, "-c", CODE], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "CORE-OK" in result.stdout
    assert "sklearn_predmodels[vision]" in result.stdout
    assert "sklearn_predmodels[aaa]" in result.stdout
