"""Group (patient) labels of the mixed-effects estimators, compared as exact keys."""

import numbers

import numpy as np

__all__ = ["first_column", "group_labels", "joint_codes", "label_codes"]

# integers up to this magnitude are exact in float64
_EXACT_INT = 2**53


def first_column(X):
    """Column 0 of ``X`` as given (before any conversion to float), or None."""
    if hasattr(X, "iloc"):  # a pandas DataFrame
        return np.asarray(X.iloc[:, 0]) if X.shape[1] else None
    if isinstance(X, np.ndarray):
        return X[:, 0] if X.ndim == 2 and X.shape[1] else None
    if hasattr(X, "toarray") or hasattr(X, "tocsr"):  # sparse: refused by validation
        return None
    try:
        arr = np.asarray(X, dtype=object)
    except (TypeError, ValueError):
        return None
    return arr[:, 0] if arr.ndim == 2 and arr.shape[1] else None


def _object_keys(values, name):
    """Python numbers of an object array of labels (ints kept exact)."""
    keys = []
    for v in values.tolist():
        if isinstance(v, numbers.Integral):
            keys.append(int(v))
        elif isinstance(v, numbers.Real) and np.isfinite(v):
            keys.append(float(v))
        elif isinstance(v, numbers.Real):
            raise ValueError(f"{name} contains NaN or infinity.")
        else:
            raise ValueError(
                f"{name} must be numeric labels (e.g. patient ids); got {v!r}."
            )
    return keys


def group_labels(values, name="groups"):
    """Group labels as exact keys: a float64 array when that is exact, else objects.

    Labels are compared as labels, never rounded: integers beyond ``2**53`` that
    float64 would merge (``2**60`` and ``2**60 + 1``) are kept as Python ints in
    an object array. Labels must be finite real numbers.

    Parameters
    ----------
    values : array-like of shape (n,)
    name : str, default="groups"
        The argument's name, for the messages.

    Returns
    -------
    labels : ndarray of shape (n,)
        ``float64`` when every label is exactly a float64, else ``object``.
    """
    values = np.asarray(values)
    kind = values.dtype.kind
    if kind in "fb":
        labels = values.astype(np.float64)
        if not np.all(np.isfinite(labels)):
            raise ValueError(f"{name} contains NaN or infinity.")
        return labels
    if kind in "iu":
        if values.size == 0 or (
            int(values.min()) >= -_EXACT_INT and int(values.max()) <= _EXACT_INT
        ):
            return values.astype(np.float64)
        keys = [int(v) for v in values.tolist()]
    elif kind == "O":
        keys = _object_keys(values, name)
    else:
        raise ValueError(
            f"{name} must be numeric labels (e.g. patient ids); got dtype "
            f"{values.dtype}."
        )
    if all(_exact_in_float(k) for k in keys):  # distinct labels stay distinct
        return np.array(keys, dtype=np.float64)
    out = np.empty(len(keys), dtype=object)
    out[:] = keys
    return out


def _exact_in_float(key):
    try:
        return float(key) == key
    except OverflowError:  # an int beyond float64's range
        return False


def label_codes(known, labels):
    """Index of each of ``labels`` in the sorted unique ``known``, -1 where absent."""
    if len(known) == 0:
        return np.full(len(labels), -1, dtype=np.int64)
    if known.dtype != object and labels.dtype != object:
        idx = np.clip(np.searchsorted(known, labels), 0, len(known) - 1)
        return np.where(known[idx] == labels, idx, -1).astype(np.int64)
    lookup = {key: i for i, key in enumerate(known.tolist())}
    return np.array([lookup.get(k, -1) for k in labels.tolist()], dtype=np.int64)


def joint_codes(first, second):
    """Integer codes of two label arrays in one shared label space."""
    both = np.concatenate([first, second])
    if both.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    _, codes = np.unique(both, return_inverse=True)
    codes = codes.ravel().astype(np.int64)
    return codes[: len(first)], codes[len(first) :]
