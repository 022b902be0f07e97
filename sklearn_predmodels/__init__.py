"""sklearn_predmodels: predictive models for robotics and biomedicine.

scikit-learn-compatible estimators for the methods of a dissertation in two parts:

* **Robot localization from an omnidirectional camera** (chapters 2-3): panoramic
  image features, whitening, per-feature Gaussian-process maps with
  maximum-likelihood localization and backward feature elimination, group-lasso
  localization smoothed by extended Kalman / particle filters.
* **Abdominal aortic aneurysm growth** (chapters 4-5): dynamic Gaussian-process
  implicit surfaces, probabilistic-collocation surrogates of a growth-and-remodeling
  simulator, deep belief networks and mixed-effects growth models.

Every public name is imported on first use (see ``_lazy``), so importing the
package is cheap and optional dependencies are only needed by what uses them.
"""

from ._lazy import attach

__version__ = "0.1.0"

__getattr__, __dir__, __all__ = attach(
    __name__,
    submodules=[
        "datasets",
        "decomposition",
        "feature_extraction",
        "feature_selection",
        "filtering",
        "gaussian_process",
        "linear_model",
        "metrics",
        "neural_network",
        "plotting",
        "surrogate",
        "utils",
    ],
    submod_attrs={
        "feature_extraction": ["PanoramaFeatures"],
        "decomposition": ["WhiteningSVD"],
        "gaussian_process": ["GPFieldLocalizer", "DGPISRegressor"],
        "feature_selection": ["BackwardElimination"],
        "linear_model": [
            "GroupLassoLocalizer",
            "MixedEffectsGrowth",
            "NextScanMixedEffects",
        ],
        "filtering": ["KalmanSmoother"],
        "surrogate": ["PCMSurrogate"],
        "neural_network": ["DBNRegressor", "MDCForecaster"],
        "plotting": [
            "DiameterForecastDisplay",
            "EliminationPathDisplay",
            "GPFieldDisplay",
            "SobolDisplay",
            "SurfaceSectionDisplay",
            "TrajectoryDisplay",
        ],
    },
)
__all__ = ["__version__", *__all__]
