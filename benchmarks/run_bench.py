"""Run the benchmark: the same as ``logproc bench`` (see ``--help``).

Example: ``python benchmarks/run_bench.py --configs gt`` scores every case's GT against itself.
"""

from __future__ import annotations

import sys

from logproc.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
