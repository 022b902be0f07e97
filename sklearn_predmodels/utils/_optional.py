"""Optional dependencies, imported on first use with an error that names the extra.

The core install is numpy, scipy, scikit-learn, joblib, threadpoolctl and trimesh.
Each family's heavier dependency comes with an extra:

- ``vision``: OpenCV (``opencv-python-headless``), for the panorama features and
  the panoramic-world simulator;
- ``aaa``: scikit-image, whose marching cubes build the simulated aorta surfaces
  (``make_aaa_scans``) and ``DGPISRegressor.predict_mesh``;
- ``deep``: torch and skorch, for the deep belief network;
- ``plot``: matplotlib, for the displays.

A module that needs one imports the proxy below at module level (``from
..utils._optional import cv2``); the real import happens on the first attribute
access, so importing the package, or a family that does not use it, never needs it.
"""

import importlib

__all__ = ["cv2", "optional_import"]

_EXTRAS = {
    "cv2": ("vision", "opencv-python-headless"),
    "skimage": ("aaa", "scikit-image"),
}


def optional_import(module):
    """Import ``module``, or raise an ImportError naming the extra that installs it.

    Parameters
    ----------
    module : str
        A top-level module name listed in the extras above (``"cv2"``, ``"skimage"``)
        or one of its submodules (``"skimage.measure"``).

    Returns
    -------
    module : module
    """
    top = module.split(".")[0]
    extra, package = _EXTRAS[top]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"{module} (the {package} package) is needed here; install it with "
            f"pip install sklearn_predmodels[{extra}]"
        ) from exc


class _LazyModule:
    """A module imported on first attribute access, through :func:`optional_import`."""

    def __init__(self, name):
        self._name = name

    def __getattr__(self, attr):
        return getattr(optional_import(self._name), attr)

    def __repr__(self):
        return f"<lazily imported module {self._name!r}>"


cv2 = _LazyModule("cv2")
