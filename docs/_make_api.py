"""Regenerate docs/api.rst from the public namespaces (run after adding a public name).

``tests/project/test_docs.py`` fails when api.rst misses a public name.
"""

import pkgutil
from pathlib import Path

import sklearn_predmodels

TITLES = {
    "feature_extraction": "Panoramic image features",
    "decomposition": "Whitening",
    "gaussian_process": "Gaussian processes",
    "feature_selection": "Feature selection",
    "linear_model": "Linear models",
    "filtering": "Filtering and smoothing",
    "surrogate": "Surrogates",
    "neural_network": "Neural networks",
    "datasets": "Datasets: simulators and loaders",
    "metrics": "Metrics",
    "plotting": "Plotting",
    "utils": "Utilities",
}


def render():
    lines = ["API reference", "=============", ""]
    subpackages = [
        m.name
        for m in pkgutil.iter_modules(sklearn_predmodels.__path__)
        if m.ispkg and not m.name.startswith("_")
    ]
    for name in sorted(subpackages, key=list(TITLES).index):
        module = __import__(f"sklearn_predmodels.{name}", fromlist=["__all__"])
        title = f"``sklearn_predmodels.{name}``: {TITLES[name]}"
        lines += [
            title,
            "-" * len(title),
            "",
            f".. currentmodule:: sklearn_predmodels.{name}",
            "",
        ]
        lines += [".. autosummary::", "   :toctree: generated/", ""]
        lines += [f"   {public}" for public in module.__all__] + [""]
    # the inherited RegressorMixin.score docstring refers to sklearn's
    # :ref:`r2_score` user-guide label, which an offline build cannot resolve
    lines += [
        ".. _r2_score:",
        "",
        "Scores",
        "------",
        "",
        "The ``score`` of every regressor here is scikit-learn's coefficient of",
        "determination :math:`R^2` of the predictions (``sklearn.metrics.r2_score``),",
        "averaged uniformly over outputs (positions, curve sites).",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    Path(__file__).with_name("api.rst").write_text(render())
