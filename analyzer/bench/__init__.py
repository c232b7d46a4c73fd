"""`python -m analyzer.bench`: servoshark against tshark, on generated captures.

Not a test: the numbers are the machine's. It writes a pcapng of `--frames` frames (a master
polling six servos at 1 Mbaud, random field values, one block per frame) and one of
`--big-frames`, then measures, in CPU seconds (user + system, of child processes, the best
of `--repeat` runs):

- the splitter alone over the capture's bytes in 64 KiB blocks, in MB/s;
- the splitter's worst case, `--worst-bytes` of false headers each claiming the longest
  extended length (WORST repeated), fed whole and a byte at a time (a live port), in MB/s,
  on the compiled core and on the pure-Python path;
- `servoshark decode --format jsonl` and `servoshark check`, in frames/s, on the compiled
  core and on the pure-Python path (SERVOSHARK_PURE=1);
- with tshark installed, tshark with servoshark's generated Lua dissector (`servoshark
  wireshark print`) and with a minimal hand-written one (minimal.lua), `-T fields` with
  five fields, on the same file, and each figure as a ratio to the minimal one;
- the TUI's frame index of `--view-frames` frames: time to the first rows and to the whole
  index, then a display filter over all of it, and the view's peak RSS;
- decode and check of the big capture once each: frames/s and peak RSS (streaming: flat).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import resource
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from analyzer.core import BACKEND
from dissectors.envelope import COMMAND, RESPONSE, envelope

from ..options import char_ns

HERE = Path(__file__).parent
MINIMAL_LUA = HERE / "minimal.lua"
SERVOS = (1, 2, 3, 4, 5, 6)
BAUD = 1_000_000
INTERVAL_NS = 6_000_000  # a command every 6 ms: inside the document's 5-10 ms, so a clean bus
TURNAROUND_NS = 400_000
FIELDS = ("frame.number", "servoshark.cmd_id", "servoshark.servo_id", "servoshark.position",
          "servoshark.checksum_ok")
# A false header claiming the longest extended length (a sync of 254 records): repeated, every
# candidate spans the longest frame and 600 other headers, the splitter's hardest input.
WORST = bytes.fromhex("124c19ffe50e")


# -- the capture ---------------------------------------------------------------------------
def frames(count: int, seed: int = 1) -> Iterator[tuple[int, bytes]]:
    """(time of the last byte, frame) of a master polling SERVOS: data monitor and read
    position in turn, each answered after TURNAROUND_NS, field values at random."""
    rng = random.Random(seed)
    ch = char_ns(BAUD)
    monitor, position = struct.Struct("<BHHHHBlh"), struct.Struct("<Bh")
    asks = {s: (envelope(COMMAND, 0x16, bytes((s,))), envelope(COMMAND, 0x0A, bytes((s,)))) for s in SERVOS}
    pos = {s: rng.randint(-900, 900) for s in SERVOS}
    t = 1_700_000_000_000_000_000
    made = 0
    cycle = 0
    while made < count:
        for s in SERVOS:
            pos[s] = max(-1800, min(1800, pos[s] + rng.randint(-15, 15)))
            if cycle % 2 == 0:
                ask = asks[s][0]
                answer = envelope(RESPONSE, 0x16, monitor.pack(
                    s, 7800 + rng.randint(-40, 40), rng.randint(0, 120), rng.randint(0, 900),
                    1836 + rng.randint(-20, 20), 0, pos[s], 0))
            else:
                ask = asks[s][1]
                answer = envelope(RESPONSE, 0x0A, position.pack(s, pos[s]))
            ask_end = t + (len(ask) - 1) * ch
            yield ask_end, ask
            yield ask_end + TURNAROUND_NS + len(answer) * ch, answer
            made += 2
            t += INTERVAL_NS
            if made >= count:
                return
        cycle += 1


def write_capture(path: Path, count: int, seed: int = 1) -> None:
    """A pcapng of `count` frames, one Enhanced Packet Block each, link type USER0, ns times."""
    shb = struct.pack("<IIIHHq", 0x0A0D0D0A, 28, 0x1A2B3C4D, 1, 0, -1) + struct.pack("<I", 28)
    tsresol = struct.pack("<HHB3x", 9, 1, 9)  # if_tsresol 10^-9
    idb_body = struct.pack("<HHI", 147, 0, 0) + tsresol + struct.pack("<HH", 0, 0)
    idb = struct.pack("<II", 1, 12 + len(idb_body)) + idb_body + struct.pack("<I", 12 + len(idb_body))
    head = struct.Struct("<IIIIIII")
    with open(path, "wb") as f:
        f.write(shb + idb)
        out = []
        for t_ns, data in frames(count, seed):
            pad = -len(data) % 4
            total = 32 + len(data) + pad
            out.append(head.pack(6, total, 0, t_ns >> 32, t_ns & 0xFFFFFFFF, len(data), len(data)) + data
                       + b"\0" * pad + total.to_bytes(4, "little"))
            if len(out) >= 65536:
                f.write(b"".join(out))
                out.clear()
        f.write(b"".join(out))


# -- measuring -------------------------------------------------------------------------------
class Run:
    def __init__(self, cpu_s: float, rss_mib: float, wall_s: float) -> None:
        self.cpu_s, self.rss_mib, self.wall_s = cpu_s, rss_mib, wall_s


def run(argv: list[str], env: dict[str, str] | None = None) -> Run:
    """One child process, output discarded: its CPU seconds and peak RSS (from wait4)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, **(env or {})})
    assert p.stderr is not None
    err = p.stderr.read()
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode not in (0, 1):  # check exits 1 when it fails the bus; the bench's bus is clean
        raise RuntimeError(f"{' '.join(argv[:3])}... failed ({p.returncode}): {err.decode()[-300:]}")
    return Run(usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, time.perf_counter() - t0)


def best(argv: list[str], repeat: int, env: dict[str, str] | None = None) -> Run:
    runs = [run(argv, env) for _ in range(repeat)]
    return min(runs, key=lambda r: r.cpu_s)


def servoshark(*args: str) -> list[str]:
    return [sys.executable, "-m", "analyzer", *args]


PURE = {"SERVOSHARK_PURE": "1"}


def _split_mb_s(path: Path, repeat: int) -> float:
    """The splitter alone over the capture's packet bytes, 64 KiB at a time, in this process."""
    from analyzer.framing import split
    from analyzer.model import Chunk
    from analyzer.sources import open_capture

    data = b"".join(c.data for c in open_capture(str(path)).chunks)
    blocks = [Chunk(None, data[i : i + 65536]) for i in range(0, len(data), 65536)]
    t = min(_cpu(lambda: sum(1 for _ in split(blocks))) for _ in range(repeat))
    return len(data) / 1e6 / t


def _split_worst(size: int, repeat: int) -> dict[str, str | float]:
    """The splitter over `size` bytes of WORST, whole and a byte at a time, in MB/s, on this
    process's core (the parent runs one child per core)."""
    from analyzer.framing import split
    from analyzer.model import Chunk

    data = (WORST * (size // len(WORST) + 1))[:size]
    feeds = {"whole": [Chunk(None, data)], "bytes": [Chunk(None, data[i : i + 1]) for i in range(size)]}

    def rate(chunks: list[Chunk]) -> float:
        return size / 1e6 / min(_cpu(lambda: sum(1 for _ in split(chunks))) for _ in range(repeat))

    return {"core": BACKEND, **{mode: rate(chunks) for mode, chunks in feeds.items()}}


def _cpu(fn: Callable[[], object]) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def _tshark(path: Path, lua: Path, repeat: int) -> Run:
    fields = [a for f in FIELDS for a in ("-e", f)]
    return best(["tshark", "-X", f"lua_script:{lua}", "-r", str(path), "-T", "fields", *fields], repeat)


VIEW_FILTER = "servo == 1 && cmd == data_monitor"


def _view(path: str) -> dict[str, float | None]:
    """Open `path` in the TUI, headless, and time it (this process is the view's alone)."""
    from analyzer.commands.decode import compiled_filter
    from analyzer.sources import open_capture
    from analyzer.tui.app import ViewApp

    filtered: dict[str, float] = {}

    async def go() -> ViewApp:
        app = ViewApp(open_capture(path), clock=False)
        async with app.run_test(size=(150, 45)) as pilot:
            while not app.index.done:
                await pilot.pause(0.1)
            await pilot.pause()
            start = time.perf_counter()  # then a filter over the whole index, as typed in the bar
            app.apply_filter(VIEW_FILTER, compiled_filter(VIEW_FILTER))
            while not app._filter_done():
                await pilot.pause(0.05)
            filtered.update(filter_s=time.perf_counter() - start, matches=len(app.frame_list.shown))
        return app

    app = asyncio.run(go())
    return {"records": app.index.count, "first_paint_s": app.first_paint_s, "indexed_s": app.indexed_s,
            **filtered, "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


# -- the report ------------------------------------------------------------------------------
def _report_worst(size: int, repeat: int) -> None:
    """The worst case on each core, each in a child process (the core is chosen at import)."""
    rates = []
    for env in ({}, PURE):
        out = subprocess.run([sys.executable, "-m", "analyzer.bench", "--worst", str(size), "--repeat", str(repeat)],
                             capture_output=True, text=True, env={**os.environ, **env}, timeout=3600)
        if out.returncode:
            print(f"  split, worst case: failed: {out.stderr.strip().splitlines()[-1:]}")
            return
        rates.append(json.loads(out.stdout))
    print(f"  split, worst case ({size:,} bytes of {WORST.hex(' ')} repeated), MB/s: "
          + "; ".join(f"{r['core']} core {r['whole']:.2f} whole, {r['bytes']:.2f} byte by byte" for r in rates))


def _line(name: str, frames_n: int, r: Run, ref: float | None = None) -> str:
    fps = frames_n / r.cpu_s
    ratio = f"  {fps / ref:6.2f}x tshark+minimal Lua" if ref else ""
    return f"  {name:44} {r.cpu_s:7.2f} s CPU {fps:>10,.0f} frames/s {r.rss_mib:6.0f} MiB{ratio}"


def _count(least: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
        if n < least:
            raise argparse.ArgumentTypeError(f"at least {least}: {n}")
        return n
    return parse


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m analyzer.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=_count(2), default=200_000, help="frames in the main capture (default 200000)")
    ap.add_argument("--big-frames", type=_count(0), default=10_000_000,
                    help="frames in the capture decode and check stream once, for memory (default 10000000; 0: none)")
    ap.add_argument("--view-frames", type=_count(0), default=1_000_000,
                    help="frames in the capture the TUI indexes (default 1000000; 0: none)")
    ap.add_argument("--worst-bytes", type=_count(0), default=1_000_000,
                    help="bytes of the splitter's worst case, split whole and a byte at a time (default 1000000; "
                         "0: none)")
    ap.add_argument("--repeat", type=_count(1), default=3,
                    help="runs of each measurement; the best is reported (default 3)")
    ap.add_argument("--dir", type=Path, help="where the generated captures go (default: a temporary folder)")
    ap.add_argument("--view", metavar="PCAPNG", help=argparse.SUPPRESS)  # the child: measure the TUI on it
    ap.add_argument("--worst", type=_count(1), help=argparse.SUPPRESS)  # the child: split that many bytes of WORST
    args = ap.parse_args(argv)
    if args.dir is not None and args.dir.exists() and not args.dir.is_dir():
        ap.error(f"--dir: not a folder: {args.dir}")
    if args.view:
        print(json.dumps(_view(args.view)))
        return 0
    if args.worst:
        print(json.dumps(_split_worst(args.worst, args.repeat)))
        return 0
    if args.dir is not None:
        args.dir.mkdir(parents=True, exist_ok=True)
        _report(args, args.dir)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            _report(args, Path(tmp))
    return 0


def _capture(folder: Path, count: int, seed: int = 1) -> Path:
    path = folder / (f"polling-{count}.pcapng" if seed == 1 else f"polling-{count}-{seed}.pcapng")
    if not path.exists():
        print(f"writing {path.name}...", flush=True)
        write_capture(path, count, seed)
    return path


def _report(args: argparse.Namespace, folder: Path) -> None:
    n, repeat = args.frames, args.repeat
    path = _capture(folder, n)
    print(f"servoshark ({BACKEND} core) on {n:,} frames, {path.stat().st_size / 1e6:.1f} MB pcapng "
          f"(six servos polled at 1 Mbaud); CPU seconds, best of {repeat}")
    print(f"  split, 64 KiB blocks: {_split_mb_s(path, repeat):.1f} MB/s")
    if args.worst_bytes:
        _report_worst(args.worst_bytes, repeat)
    tshark = shutil.which("tshark")
    ref = None
    if tshark:
        with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as lua:
            lua.write(subprocess.run(servoshark("wireshark", "print"), capture_output=True, text=True,
                                     check=True).stdout)
        try:
            generated = _tshark(path, Path(lua.name), repeat)
        finally:
            os.unlink(lua.name)
        minimal = _tshark(path, MINIMAL_LUA, repeat)
        bare = best(["tshark", "-r", str(path), "-T", "fields", "-e", "frame.number"], repeat)
        ref = n / minimal.cpu_s  # the ratio is to the strongest honest reference: a lean dissector
        print(_line("tshark + servoshark's Lua, -T fields", n, generated, ref))
        print(_line("tshark + a minimal Lua, -T fields", n, minimal, ref))
        print(_line("tshark, no dissector", n, bare, ref))
    else:
        print("  tshark is not installed: no comparison")
    rows = [("decode --format jsonl", ["decode", str(path), "--format", "jsonl"]), ("check", ["check", str(path)])]
    for name, cmd in rows:
        for label, env in (("", None), (", pure Python", PURE)):
            print(_line(name + label, n, best(servoshark(*cmd), repeat, env), ref))
    if args.view_frames:
        view_path = _capture(folder, args.view_frames)
        out = subprocess.run([sys.executable, "-m", "analyzer.bench", "--view", str(view_path)],
                             capture_output=True, text=True, timeout=3600)
        if out.returncode:
            print(f"  view: failed: {out.stderr.strip().splitlines()[-1:]}")
        else:
            r = json.loads(out.stdout)
            print(f"  view of {r['records']:,} frames (wall seconds): first rows {r['first_paint_s']:.2f} s, whole "
                  f"index {r['indexed_s']:.2f} s ({r['records'] / r['indexed_s']:,.0f} frames/s), "
                  f"filter {VIEW_FILTER!r} {r['filter_s']:.2f} s ({r['matches']:,} match), "
                  f"peak RSS {r['peak_rss_mib']:.0f} MiB")
        other = _capture(folder, args.view_frames, seed=2)  # the same poll, other field values
        print(_line(f"diff of two {args.view_frames:,}-frame captures", args.view_frames,
                    run(servoshark("diff", str(view_path), str(other)))))
    if args.big_frames:
        big = _capture(folder, args.big_frames)
        print(f"streaming {args.big_frames:,} frames ({big.stat().st_size / 1e6:.0f} MB), once each:")
        for name, cmd in rows:
            print(_line(name, args.big_frames, run(servoshark(*cmd[:1], str(big), *cmd[2:]))))
