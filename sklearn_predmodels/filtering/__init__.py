"""Kalman filtering and smoothing: vehicle kinematics (ch. 3) and linear-Gaussian grids (ch. 4, Appendix A)."""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_kalman_smoother": ["KalmanSmoother"],
        "_linear_gaussian": [
            "kalman_smooth_diagonal",
            "em_diagonal",
            "kalman_smooth_block",
            "em_block",
        ],
    },
)
