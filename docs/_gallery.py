"""sphinx-gallery settings: the examples run in quick mode and show the figures they save.

The examples save their figures as PNG files in ``SKLEARN_PREDMODELS_FIGURE_DIR`` (and
close them), so the gallery's scraper collects the files each example wrote instead of
the open matplotlib figures.
"""

import os
import shutil
import tempfile
from pathlib import Path

FIGURE_DIR = Path(tempfile.mkdtemp(prefix="sklearn_predmodels_gallery_"))
os.environ["SKLEARN_PREDMODELS_QUICK"] = "1"
os.environ["SKLEARN_PREDMODELS_FIGURE_DIR"] = str(FIGURE_DIR)
os.environ["MPLBACKEND"] = "Agg"
# sphinx-gallery runs the examples without __file__: tell them where the real data is
os.environ.setdefault(
    "SKLEARN_PREDMODELS_DATA",
    str(Path(__file__).resolve().parents[2] / "shared" / "data"),
)

_seen = set()


def saved_png_scraper(block, block_vars, gallery_conf):
    """Copy the PNG files written since the last call into the gallery's image paths."""
    from sphinx_gallery.scrapers import figure_rst

    new = sorted(p for p in FIGURE_DIR.glob("*.png") if p not in _seen)
    image_names = []
    for png, target in zip(new, block_vars["image_path_iterator"]):
        shutil.copyfile(png, target)
        image_names.append(target)
        _seen.add(png)
    return figure_rst(image_names, gallery_conf["src_dir"])


sphinx_gallery_conf = {
    "examples_dirs": "../examples",
    "gallery_dirs": "auto_examples",
    # every chapter example runs; set SKLEARN_PREDMODELS_GALLERY_PATTERN to build a subset
    "filename_pattern": os.environ.get("SKLEARN_PREDMODELS_GALLERY_PATTERN", r"/ch\d"),
    "image_scrapers": (saved_png_scraper,),
    "abort_on_example_error": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "reset_modules": (),
    "show_memory": False,
    "write_computation_times": False,
}
