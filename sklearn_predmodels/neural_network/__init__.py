"""Deep belief networks and the maximum-diameter-curve forecaster (dissertation sections 5.2, 5.4)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_dbn": ["DBNRegressor"],
        "_mdc_forecaster": ["MDCForecaster", "gp_scale_estimator"],
        "_mdc_scale": ["shrunk_rate_bias"],
    },
)
