"""Deep belief networks and the maximum-diameter-curve forecaster (seed sections 5.2, 5.4)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_dbn": ["DBNRegressor"],
        "_mdc_forecaster": ["MDCForecaster"],
    },
)
