"""Helpers shared by the benchmark scripts (run them from the repository root).

``best_of`` times a call. ``Report`` collects what a script prints into the markdown of
its section of the benchmarks page: the command that reproduces it, the machine and the
date come first, then the script's tables and notes, so ``docs/benchmarks.md`` only ever
holds the figures of the latest run of each script (``--write`` stores them).
"""

import datetime
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def best_of(fn, *args, repeat=3):
    """Best wall time of ``repeat`` calls of ``fn(*args)``, and the last result."""
    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn(*args)
        times.append(time.perf_counter() - start)
    return min(times), out


def _cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_description():
    """One line: CPU, cores, memory, OS, Python and the numerical libraries' versions."""
    import numpy
    import scipy
    import sklearn

    try:
        pages = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        memory = f", {pages / 1024**3:.0f} GiB"
    except (ValueError, OSError, AttributeError):
        memory = ""
    versions = (
        f"numpy {numpy.__version__}, scipy {scipy.__version__}, "
        f"scikit-learn {sklearn.__version__}"
    )
    if "torch" in sys.modules:
        versions += f", torch {sys.modules['torch'].__version__}"
    return (
        f"{_cpu_model()} ({platform.machine()}), {os.cpu_count()} cores{memory}, "
        f"{platform.system()}, Python {platform.python_version()}, {versions}"
    )


class Report:
    """Print a benchmark's results and, with ``--write``, store them as its docs section.

    Parameters
    ----------
    topic : str
        Name of the section file, ``docs/_benchmarks/<topic>.md``.
    title : str
        Section heading.
    """

    def __init__(self, topic, title):
        self.topic, self.title = topic, title
        self.write = "--write" in sys.argv
        self.lines = []
        self.load_start = os.getloadavg()[0]
        script = Path(sys.argv[0]).resolve()
        try:
            script = script.relative_to(ROOT)
        except ValueError:
            pass
        args = [a for a in sys.argv[1:] if a != "--write"]  # the command to reproduce
        self.command = " ".join(["python", str(script), *args])
        print(f"machine: {machine_description()}; load {self.load_start:.2f}")

    def text(self, paragraph):
        """Add a paragraph (printed, and stored in the section)."""
        print(paragraph)
        self.lines += [paragraph, ""]

    def table(self, header, rows):
        """Add a markdown table: ``header`` a list of column names, ``rows`` lists of cells."""
        rendered = [
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
            *("| " + " | ".join(str(c) for c in row) + " |" for row in rows),
        ]
        print("\n".join(rendered))
        self.lines += [*rendered, ""]

    def finish(self):
        """Store the section (with ``--write``) and rebuild ``docs/benchmarks.md``."""
        if not self.write:
            return
        load_end = os.getloadavg()[0]
        stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")
        try:
            commit = subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"],
                cwd=ROOT,
                capture_output=True,
                text=True,
                check=False,
            ).stdout.strip()
        except OSError:
            commit = ""
        head = [
            f"## {self.title}",
            "",
            f"`{self.command}` on {stamp}" + (f" (commit {commit})" if commit else ""),
            f"; {machine_description()}; load average {self.load_start:.1f} at the start, "
            f"{load_end:.1f} at the end.",
            "",
        ]
        head[2] = head[2] + head.pop(3)
        out = ROOT / "docs" / "_benchmarks" / f"{self.topic}.md"
        out.write_text("\n".join(head + self.lines).rstrip() + "\n")
        sys.path.insert(0, str(ROOT / "docs"))
        from _make_benchmarks import main as rebuild

        rebuild()
        print(f"wrote {out.relative_to(ROOT)} and docs/benchmarks.md")
