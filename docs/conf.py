"""Sphinx configuration: builds offline (no intersphinx, no remote themes)."""

import sys
from pathlib import Path

import sklearn_predmodels

sys.path.insert(0, str(Path(__file__).parent))
from _gallery import sphinx_gallery_conf  # noqa: E402, F401

project = "sklearn_predmodels"
author = "sklearn_predmodels developers"
release = version = sklearn_predmodels.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # a MathJax copy in _static: no CDN
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = [
    "_build",
    "_benchmarks",
    "auto_examples/*.ipynb",
    "auto_examples/*.py",
]
autosummary_generate = True
templates_path = ["_templates"]
# The build is offline (no intersphinx): references into other projects cannot resolve,
# so nitpicky mode (`-n`, run by CI with `-W`) checks only this package's own targets.
nitpick_ignore_regex = [
    (
        r"py:.*",
        r"(sklearn|numpy|scipy|trimesh|torch|skorch|statsmodels|matplotlib"
        r"|joblib|pandas|filterpy|chaospy|cv2|skimage|dask|distributed)(\..*)?",
    ),
    (r"py:.*", r"(array-like|ndarray|callable|optional|default)"),
    # private helpers named in docstrings (base classes, progress, resampling) are not
    # part of the API reference
    (r"py:.*", r"sklearn_predmodels(\.\w+)*\._\w+(\.\w+)*"),
]
autodoc_default_options = {
    "members": True,
    "inherited-members": False,
    # sklearn's generated metadata-routing setters document sklearn, not us
    "exclude-members": ",".join(
        f"set_{method}_request"
        for method in (
            "fit",
            "partial_fit",
            "predict",
            "score",
            "transform",
            "inverse_transform",
            "split",
        )
    ),
}
numpydoc_show_class_members = False
numpydoc_validation_checks = set()
myst_enable_extensions = ["dollarmath", "amsmath"]
html_theme = "alabaster"
suppress_warnings = ["myst.header", "config.cache"]
html_static_path = ["_static"]
html_css_files = ["predmodels.css"]
