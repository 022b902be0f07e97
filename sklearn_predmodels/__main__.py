"""Run every chapter's pipeline end to end on the embedded default data.

Usage::

    python -m sklearn_predmodels            # quick settings, a few minutes at most
    python -m sklearn_predmodels --full     # the examples' larger settings
    python -m sklearn_predmodels --only ch2 ch4
"""

import argparse
import importlib
import sys
import time
import traceback

from ._demo import CHAPTERS


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m sklearn_predmodels",
        description="Run the library's pipelines on its simulated default data.",
    )
    parser.add_argument("--full", action="store_true", help="larger settings")
    parser.add_argument(
        "--only",
        nargs="+",
        metavar="CHAPTER",
        help="run only these demo modules (e.g. ch2 ch5_pcm features)",
    )
    args = parser.parse_args(argv)

    selected = CHAPTERS
    if args.only:
        wanted = {name.lstrip("_") for name in args.only}
        known = {module.lstrip("_") for module, _ in CHAPTERS}
        unknown = wanted - known
        if unknown:
            parser.error(
                f"unknown chapters {sorted(unknown)}; choose from {sorted(known)}"
            )
        selected = [(m, t) for m, t in CHAPTERS if m.lstrip("_") in wanted]

    failures = []
    start_all = time.perf_counter()
    for module_name, title in selected:
        print(f"\n=== {title} ===", flush=True)
        start = time.perf_counter()
        try:
            module = importlib.import_module(f"sklearn_predmodels._demo.{module_name}")
            module.run(quick=not args.full)
        except Exception:  # report every chapter, then fail
            traceback.print_exc()
            failures.append(module_name)
        print(f"--- {time.perf_counter() - start:.1f} s", flush=True)

    print(f"\nAll done in {time.perf_counter() - start_all:.1f} s.")
    if failures:
        print(f"FAILED: {', '.join(failures)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
