"""Assemble docs/benchmarks.md from the per-topic results in docs/_benchmarks/*.md.

Each benchmark script in benchmarks/ prints its numbers; run with ``--write`` it stores them,
headed by the command, the machine and the date, in docs/_benchmarks/<topic>.md and calls
:func:`main`, which rebuilds the page from those sections (so the page holds the latest run
of every script, nothing older).
"""

from pathlib import Path

HERE = Path(__file__).parent
ORDER = [
    "whitening",
    "panorama",
    "gp_field",
    "backward_elimination",
    "group_lasso",
    "ch3",
    "ch4",
    "dgpis_large",
    "pcm",
    "dbn",
    "mdc_scale",
    "mixed_effects",
    "stress",
]

HEADER = """# Benchmarks

Every speed target is checked by a script in `benchmarks/` that times our code and the
anchor side by side in one run and prints the ratio (never by timed unit tests). Each
section gives the command that reproduces it, the machine and the date of its run;
`python benchmarks/bench_<topic>.py --write` reruns one and rewrites its section.

"""


def render():
    parts = {p.stem: p.read_text().strip() for p in HERE.glob("_benchmarks/*.md")}
    names = [n for n in ORDER if n in parts] + sorted(set(parts) - set(ORDER))
    return HEADER + "\n\n".join(parts[n] for n in names) + "\n"


def main():
    """Write docs/benchmarks.md from the sections."""
    (HERE / "benchmarks.md").write_text(render())


if __name__ == "__main__":
    main()
