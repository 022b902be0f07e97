"""The HTML representation of our estimators links to their API page.

scikit-learn's estimator diagram shows a "?" link to the documentation of each estimator
whose top-level module equals ``_doc_link_module``; the mixin points it at this package's
API reference (``docs/api.rst`` generates one page per public name).
"""

DOC_ROOT = "https://sklearn-predmodels.readthedocs.io/en/latest/"


class DocLinkMixin:
    """Point the estimator's HTML representation at its page of our API reference.

    Put it first among the bases (left of ``BaseEstimator``), so that its attributes take
    precedence over scikit-learn's.
    """

    _doc_link_module = "sklearn_predmodels"
    _doc_link_template = DOC_ROOT + "generated/{estimator_module}.{estimator_name}.html"
