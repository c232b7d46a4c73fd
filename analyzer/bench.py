"""`python -m analyzer.bench`: splitter and decode throughput on a generated capture,
and the TUI on a generated capture of a million frames.

Not a test: numbers depend on the machine. Reports frames/s and MB/s for the
splitter alone, split + dissect, and the full decode (pairing and rules
included, as `servoshark decode` runs it) to JSON lines and to text, on one core.
Then `servoshark view` (headless, in a child process of its own) on a pcapng of
`--view-frames` frames: the time to the first painted rows, the time to the
whole index, and the process's peak RSS.
"""
from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from .analysis import analyze
from .framing import split
from .model import ESTIMATED, Chunk
from .output.jsonl import JsonlSink
from .output.text import TextSink
from .pipeline import char_ns, decode
from .sources.pcapng import PcapngWriter
from .synth import polling


class _Discard(io.TextIOBase):
    def write(self, s: str) -> int:
        return len(s)


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analyzer.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200_000, help="frames in the generated capture (default 200000)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each measurement; the best is reported")
    ap.add_argument("--view-frames", type=int, default=1_000_000,
                    help="frames in the capture the TUI opens (default 1000000; 0 leaves it out)")
    ap.add_argument("--view", metavar="PCAPNG", help=argparse.SUPPRESS)  # the child: measure the TUI on it
    args = ap.parse_args(argv)
    if args.view:
        print(json.dumps(_view(args.view)))
        return 0

    servos = (0, 1, 2, 3)
    cycles = max(1, args.frames // (2 * len(servos)))
    reads = list(polling(servos, cycles))  # one chunk per frame, as serial reads or pcapng blocks
    data = b"".join(c.data for c in reads)
    blocks = [Chunk(None, data[i : i + 65536]) for i in range(0, len(data), 65536)]  # a raw file
    frames = len(reads)
    mb = len(data) / 1e6
    print(f"capture: {frames} frames, {len(data)} bytes (polling {len(servos)} servos)")

    def count(items) -> int:
        return sum(1 for _ in items)

    assert count(split(blocks)) == frames
    rows = [
        ("split, 64 KiB blocks", lambda: count(split(blocks))),
        ("split, one read per frame", lambda: count(split(reads, char_ns=char_ns(115200)))),
        ("split + dissect", lambda: count(decode(reads))),
        ("decode to JSON lines", lambda: _sink(JsonlSink(_Discard()), reads)),
        ("decode to text", lambda: _sink(TextSink(_Discard()), reads)),
    ]
    for name, fn in rows:
        s = _best(fn, args.repeat)
        print(f"{name:28} {frames / s:>10,.0f} frames/s {mb / s:>7.2f} MB/s")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {rss:.0f} MiB (the generated capture is held in memory; the pipeline keeps bounded state)")
    print("a saturated 1 Mbaud bus is about 7,000 frames/s")
    if args.view_frames:
        _view_numbers(args.view_frames, servos)
    return 0


def _view_numbers(frames: int, servos: tuple[int, ...]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.pcapng")
        with open(path, "wb") as f, PcapngWriter(f) as w:
            for chunk in polling(servos, max(1, frames // (2 * len(servos)))):
                w.write(chunk)
        size = os.path.getsize(path)
        out = subprocess.run([sys.executable, "-m", "analyzer.bench", "--view", path], capture_output=True,
                             text=True, timeout=1800)
    if out.returncode:
        print(f"view: failed: {out.stderr.strip().splitlines()[-1:]}")
        return
    r = json.loads(out.stdout)
    print(f"view, {r['records']:,} frames ({size / 1e6:.1f} MB pcapng): first paint {r['first_paint_s']:.2f} s, "
          f"whole index {r['indexed_s']:.1f} s ({r['records'] / r['indexed_s']:,.0f} frames/s), "
          f"peak RSS {r['peak_rss_mib']:.0f} MiB")


def _view(path: str) -> dict:
    """Open `path` in the TUI, headless, and time it (this process is the view's alone)."""
    from .sources import open_capture
    from .tui.app import ViewApp

    async def run() -> ViewApp:
        app = ViewApp(open_capture(path), clock=False)
        async with app.run_test(size=(150, 45)) as pilot:
            while not app.index.done:
                await pilot.pause(0.1)
            await pilot.pause()
        return app

    app = asyncio.run(run())
    return {"records": app.index.count, "first_paint_s": app.first_paint_s, "indexed_s": app.indexed_s,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _sink(sink, chunks) -> None:
    """What `servoshark decode` does: split, dissect, pair, run the rules, write."""
    for ev in analyze(decode(chunks), quality=ESTIMATED):
        sink.write(ev)


if __name__ == "__main__":
    raise SystemExit(main())
