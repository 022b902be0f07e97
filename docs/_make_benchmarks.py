"""Assemble docs/benchmarks.md from the per-topic results in docs/_benchmarks/*.md.

Each benchmark script in benchmarks/ prints its numbers; its author records them, with the
machine, in docs/_benchmarks/<topic>.md. Run this after updating one.
"""

from pathlib import Path

HERE = Path(__file__).parent
ORDER = ["whitening", "panorama", "ch2", "ch3", "ch4", "pcm", "dbn", "mixed_effects"]

HEADER = """# Benchmarks

Every speed target is checked by a script in `benchmarks/` that times our code and the
anchor side by side in one run and prints the ratio (never by timed unit tests). Run one
with `python benchmarks/bench_<topic>.py`. Numbers below were measured on this project's
development machine: x86_64, 2 cores, 24 GB, no GPU, Python 3.11, numpy 2.4 (OpenBLAS),
scikit-learn 1.9.1, torch 2.13 CPU. Load averages are noted where other work was running.

"""


def render():
    parts = {p.stem: p.read_text().strip() for p in HERE.glob("_benchmarks/*.md")}
    names = [n for n in ORDER if n in parts] + sorted(set(parts) - set(ORDER))
    return HEADER + "\n\n".join(parts[n] for n in names) + "\n"


if __name__ == "__main__":
    (HERE / "benchmarks.md").write_text(render())
