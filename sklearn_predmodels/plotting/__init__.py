"""Display objects in scikit-learn's style for the package's estimators.

Each ``XxxDisplay`` stores the data it draws; its ``from_estimator`` /
``from_predictions`` classmethods compute that data from a fitted estimator or
from arrays and call :meth:`plot`, which draws on a matplotlib axes and keeps
the axes (``ax_``), the figure (``figure_``) and the artists. matplotlib (the
``plot`` extra) is imported only when a display is built or drawn.
"""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    submod_attrs={
        "_trajectory": ["TrajectoryDisplay"],
        "_gp_field": ["GPFieldDisplay"],
        "_elimination": ["EliminationPathDisplay"],
        "_surface": ["SurfaceSectionDisplay"],
        "_diameter": ["DiameterForecastDisplay"],
        "_sobol": ["SobolDisplay"],
    },
)
