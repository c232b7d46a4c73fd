"""Run a fuzz target for a while: `python -m tests.fuzz.run TARGET|all --seconds N`.

With atheris installed (`pip install -e '.[fuzz]'`), libFuzzer drives the target,
guided by coverage, starting from the target's corpus; afterwards the inputs it
found that add coverage are merged into the corpus. Without it, a mutation loop
over the corpus does the same job, blind. Either way a crashing input is saved
as `corpus/TARGET/crash-<sha>` (once for each place it crashes) with its
traceback printed: it then is the replay test's regression test, so keep it only
once the crash is fixed.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
CORPUS = HERE / "corpus"
MAX_LEN = 4096  # corpus files stay small
HANG_S = 10  # an input that takes longer is a hang


class Harness:
    """Runs one target on inputs; a crash is saved and printed once for each place it happens."""

    def __init__(self, name: str, target: Callable[[bytes], None], report: Path | None = None) -> None:
        self.name, self.target, self.report = name, target, report
        self.folder = CORPUS / name
        self.folder.mkdir(parents=True, exist_ok=True)
        self.runs = 0
        self.crashes: dict[tuple, Path] = {}

    def __call__(self, data: bytes) -> None:
        self.runs += 1
        try:
            self.target(data)
        except Exception as e:  # noqa: BLE001 - every exception here is a finding
            self.crashed(data, e)

    def crashed(self, data: bytes, e: BaseException) -> None:
        where = traceback.extract_tb(e.__traceback__)[-1]
        key = (type(e).__name__, where.filename, where.lineno)
        if key in self.crashes:
            return
        path = self.folder / f"crash-{hashlib.sha1(data).hexdigest()[:12]}"
        path.write_bytes(data)
        self.crashes[key] = path
        text = f"\n=== {self.name}: crash saved as {path.relative_to(ROOT)}\n" + "".join(traceback.format_exception(e))
        if self.report is None:
            sys.stderr.write(text)
        else:  # libFuzzer's child: its stderr is libFuzzer's progress
            with open(self.report, "a") as f:
                f.write(text)


class _Hang(Exception):
    pass


def _on_alarm(signum, frame):
    raise _Hang(f"no answer within {HANG_S} s")


def mutate_loop(harness: Harness, seconds: float, tokens: list[bytes], seed: int) -> None:
    """Blind mutation of the corpus until the time is up (the engine when atheris is missing)."""
    rng = random.Random(seed)
    pool = [p.read_bytes() for p in sorted(harness.folder.iterdir()) if p.is_file()] or [b""]
    signal.signal(signal.SIGALRM, _on_alarm)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        data = _mutated(rng.choice(pool), rng, pool, tokens)
        signal.alarm(HANG_S)
        try:
            harness(data)
        except _Hang as e:
            harness.crashed(data, e)
        finally:
            signal.alarm(0)
        if rng.random() < 0.01:
            pool.append(data)  # let mutations build on each other a little


def _mutated(data: bytes, rng: random.Random, pool: list[bytes], tokens: list[bytes]) -> bytes:
    out = bytearray(data)
    for _ in range(rng.randint(1, 6)):
        pos = rng.randint(0, len(out))
        op = rng.randrange(7)
        if op == 0 and out:  # flip a bit
            i = rng.randrange(len(out))
            out[i] ^= 1 << rng.randrange(8)
        elif op == 1 and out:  # an interesting byte
            out[rng.randrange(len(out))] = rng.choice((0, 1, 0x7F, 0x80, 0xFE, 0xFF, 0x12, 0x4C, 0x05, 0x1C))
        elif op == 2:  # delete a run
            del out[pos : pos + rng.randint(1, 16)]
        elif op == 3:  # repeat a run
            out[pos:pos] = out[pos : pos + rng.randint(1, 64)] * rng.randint(1, 8)
        elif op == 4 and tokens:
            out[pos:pos] = rng.choice(tokens)
        elif op == 5:  # splice in part of another input
            other = rng.choice(pool)
            start = rng.randint(0, len(other))
            out[pos:pos] = other[start : start + rng.randint(1, 256)]
        else:  # random bytes
            out[pos:pos] = rng.randbytes(rng.randint(1, 8))
    return bytes(out[:MAX_LEN])


def _libfuzzer(name: str, scratch: Path, flags: list[str]) -> None:
    """In a child process: libFuzzer over the target with `flags` (it exits the process when done)."""
    import atheris

    with atheris.instrument_imports(include=["analyzer", "dissectors"]):
        from tests.fuzz import targets
    harness = Harness(name, targets.TARGETS[name], report=scratch / "crashes.log")
    # libFuzzer runs argv[0] again to merge: the script that starts this child
    atheris.Setup([str(scratch / "fuzz.sh"), *flags], harness)
    atheris.Fuzz()


def run(name: str, seconds: float, engine: str, seed: int) -> dict:
    """Fuzz one target; the numbers of the run (seconds, inputs, crashes)."""
    from tests.fuzz import targets

    folder = CORPUS / name
    folder.mkdir(parents=True, exist_ok=True)
    before = {p.name for p in folder.glob("crash-*")}
    start = time.monotonic()
    if engine == "atheris":
        with tempfile.TemporaryDirectory(prefix="servoshark-fuzz-") as tmp:
            scratch = Path(tmp)
            (scratch / "found").mkdir()
            script = scratch / "fuzz.sh"
            script.write_text(f'#!/bin/sh\ncd "{ROOT}" && exec "{sys.executable}" -m tests.fuzz.run {name} '
                              f'--child "{scratch}" "$@"\n')
            script.chmod(0o755)
            (scratch / "tokens.dict").write_text(
                "".join('"' + "".join(f"\\x{b:02x}" for b in t) + '"\n' for t in targets.TOKENS[name]))
            common = [f"-max_len={MAX_LEN}", f"-timeout={HANG_S}", "-rss_limit_mb=2048",
                      f"-artifact_prefix={folder}/crash-", f"-dict={scratch / 'tokens.dict'}"]
            fuzzed = subprocess.run([str(script), *common, f"-max_total_time={int(seconds)}", "-print_final_stats=1",
                                     str(scratch / "found"), str(folder)], stderr=subprocess.PIPE, text=True)
            # Of what the run found, keep in the corpus what adds coverage to it.
            subprocess.run([str(script), *common, "-merge=1", str(folder), str(scratch / "found")],
                           capture_output=True)
            log = scratch / "crashes.log"
            sys.stderr.write(log.read_text() if log.exists() else "")
            sys.stderr.write("".join(line for line in fuzzed.stderr.splitlines(keepends=True)
                                     if re.search(r"ERROR: libFuzzer|SUMMARY|Test unit written", line)))
            runs = re.findall(r"stat::number_of_executed_units: (\d+)", fuzzed.stderr)
            inputs = int(runs[-1]) if runs else None
    else:
        harness = Harness(name, targets.TARGETS[name])
        mutate_loop(harness, seconds, targets.TOKENS[name], seed)
        inputs = harness.runs
    crashes = sorted({p.name for p in folder.glob("crash-*")} - before)
    return {"target": name, "engine": engine, "seconds": round(time.monotonic() - start),
            "inputs": inputs, "new_crashes": crashes}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.fuzz.run", description=__doc__.split("\n\n")[0])
    p.add_argument("target", help="a target of tests/fuzz/targets.py, or all")
    p.add_argument("--seconds", type=float, default=60, help="how long to run each target (default 60)")
    p.add_argument("--engine", choices=("auto", "atheris", "mutate"), default="auto",
                   help="atheris when it is installed (auto), else the mutation loop")
    p.add_argument("--seed", type=int, default=None, help="the mutation loop's seed (default: random)")
    p.add_argument("--child", metavar="SCRATCH", help=argparse.SUPPRESS)
    args, flags = p.parse_known_args(argv)
    if args.child:  # before the targets are imported, so that atheris can instrument them
        _libfuzzer(args.target, Path(args.child), flags)
        return 0
    if flags:
        p.error(f"unrecognized arguments: {' '.join(flags)}")
    from tests.fuzz.targets import TARGETS

    if args.target not in (*TARGETS, "all"):
        p.error(f"no target {args.target!r}; the targets: {', '.join(TARGETS)}, all")
    engine = args.engine
    if engine == "auto":
        try:
            import atheris  # noqa: F401
            engine = "atheris"
        except ImportError:
            engine = "mutate"
    seed = args.seed if args.seed is not None else int.from_bytes(os.urandom(4), "big")
    failed = False
    for name in TARGETS if args.target == "all" else [args.target]:
        result = run(name, args.seconds, engine, seed)
        print(f"{result['target']}: {result['seconds']} s, {result['inputs']} inputs ({result['engine']}), "
              f"new crashes: {', '.join(result['new_crashes']) or 'none'}")
        failed |= bool(result["new_crashes"])
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
