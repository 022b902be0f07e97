"""Paths of the real-data loaders: checked before any file is opened.

A path is a non-empty str or ``os.PathLike`` of str without NUL characters; a
data folder must exist, be a folder, and hold each required name as a regular
file (not a directory, FIFO or device). Errors name the argument and the path.
"""

import os
from pathlib import Path

__all__ = ["data_folder", "path_text", "regular_file"]


def path_text(path, name):
    """``path`` as a non-empty str; TypeError or ValueError naming ``name``."""
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(
            f"{name} must be a str or os.PathLike; got {type(path).__name__}."
        )
    text = os.fspath(path)
    if not isinstance(text, str):
        raise TypeError(
            f"{name} must be a str or os.PathLike of str; got {type(text).__name__}."
        )
    if not text:
        raise ValueError(f"{name} is an empty string; pass the data folder.")
    if "\x00" in text:
        raise ValueError(f"{name} contains a NUL character: {text!r}.")
    return text


def regular_file(file):
    """Refuse a directory or a special file (FIFO, device) in place of a file."""
    if file.is_dir():
        raise ValueError(f"{file} is a directory, not a file.")
    if file.exists() and not file.is_file():
        raise ValueError(f"{file} is not a regular file.")


def data_folder(path, required):
    """The data folder ``path``, checked to hold the regular files ``required``."""
    folder = Path(path_text(path, "path"))
    if not folder.exists():
        raise FileNotFoundError(
            f"data folder not found (not a folder): {folder} does not exist."
        )
    if not folder.is_dir():
        raise ValueError(
            f"path must be a folder; {folder} is a file (pass the folder that "
            f"holds {', '.join(required)})."
        )
    missing = []
    for name in required:
        regular_file(folder / name)
        if not (folder / name).is_file():
            missing.append(name)
    if missing:
        raise FileNotFoundError(f"{folder} lacks {', '.join(missing)}")
    return folder
