"""The benchmark, run as a user runs it: the splitter's worst case is a row of its report."""
from __future__ import annotations

import re
import subprocess
import sys

from analyzer.bench import WORST
from analyzer.framing import MAX_FRAME

from conftest import ROOT


def test_bench_reports_the_splitters_worst_case_on_both_cores():
    size = 2 * MAX_FRAME  # every candidate complete, and the search inside it too
    p = subprocess.run([sys.executable, "-m", "analyzer.bench", "--frames", "2", "--big-frames", "0",
                        "--view-frames", "0", "--worst-bytes", str(size), "--repeat", "1"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    rows = [line for line in p.stdout.splitlines() if "worst case" in line]
    assert len(rows) == 1, p.stdout
    rate = r"\d+\.\d\d whole, \d+\.\d\d byte by byte"
    assert re.fullmatch(rf"  split, worst case \({size:,} bytes of {WORST.hex(' ')} repeated\), MB/s: "
                        rf"(compiled|python) core {rate}; python core {rate}", rows[0]), rows[0]
