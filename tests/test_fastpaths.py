"""Each fast path gives exactly what the careful path it short-cuts gives.

- The splitter's whole-chunk path and its runs of good frames (`frame_ends`) against the hunt
  alone, on random streams cut into random reads with random stamps.
- The pcapng reader's runs of Enhanced Packet Blocks (`epb_scan`) against block by block, on
  files with several interfaces, sections, link types, times out of range and flipped bytes.
- JSON lines filled in from a layout's template against the encoder, on every layout.
- The whole decode, jsonl and check, byte for byte the same on the compiled core and on the
  pure-Python path (SERVOSHARK_PURE=1), on the golden captures.
"""
from __future__ import annotations

import importlib.util
import io
import os
import random
import struct
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analyzer import framing
from analyzer.model import Chunk, Frame
from analyzer.output.jsonl import _dumps, _tail
from analyzer.output.records import body
from analyzer.sources import pcapng
from analyzer.sources.pcapng import PcapngWriter
from dissectors import REGISTRY, dissect
from dissectors.envelope import envelope

from conftest import ROOT

SETTINGS = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FLAT = [spec for spec in REGISTRY.values() if spec.flat is not None]


def _frame(rng: random.Random) -> bytes:
    spec = rng.choice(FLAT)
    content = bytes(rng.randrange(256) for _ in range(spec.flat[0].size))
    return envelope(spec.kind, spec.cmd_id, content)


def _stream(seed: int) -> bytes:
    """Good frames, with now and then noise, a bad checksum or a frame cut short."""
    rng = random.Random(seed)
    out = bytearray()
    for _ in range(rng.randint(1, 40)):
        raw = bytearray(_frame(rng))
        roll = rng.random()
        if roll < 0.1:
            raw[-1] ^= 0xFF
        elif roll < 0.15:
            raw = raw[: rng.randint(1, len(raw))]
        elif roll < 0.2:
            out += bytes(rng.randrange(256) for _ in range(rng.randint(1, 6)))
        out += raw
    return bytes(out)


def _chunks(data: bytes, rng: random.Random, timed: bool) -> list[Chunk]:
    cuts = sorted(rng.sample(range(1, len(data)), min(len(data) - 1, rng.randint(0, 12)))) if len(data) > 1 else []
    t, chunks = 1_000_000_000, []
    for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True):
        t += rng.choice((0, 50_000, 2_000_000, -30_000))  # some reads stamped before the one before
        chunks.append(Chunk(t if timed else None, data[a:b], 0, rng.random() < 0.3))
    return chunks


def _split(chunks: list[Chunk], fast: bool, monkeypatch: pytest.MonkeyPatch) -> list[tuple]:
    with monkeypatch.context() as m:
        if not fast:
            m.setattr(framing, "frame_ends", lambda data, pos, taken: [])
        return [tuple(r) for r in framing.split(chunks, char_ns=10_000)]


@SETTINGS
@given(st.integers(0, 2**32), st.booleans())
def test_splitter_fast_paths_give_what_the_hunt_gives(seed, timed):
    rng = random.Random(seed)
    chunks = _chunks(_stream(seed), rng, timed)
    mp = pytest.MonkeyPatch()
    assert _split(chunks, True, mp) == _split(chunks, False, mp)


def _pcapng(seed: int) -> bytes:
    """Sections of one or two interfaces (USER0, and now and then another link type), packets on
    them and on interfaces no block describes, end times, a time out of range."""
    rng = random.Random(seed)
    out = io.BytesIO()
    for _ in range(rng.randint(1, 3)):
        names = ["a", "b"][: rng.randint(1, 2)]
        w = PcapngWriter(out, names)
        for _ in range(rng.randint(0, 30)):
            roll = rng.random()
            t = rng.randrange(1 << 62) if roll > 0.02 else None
            w.packet(rng.randrange(len(names) + (1 if roll < 0.05 else 0)), t, _frame(rng))
        if rng.random() < 0.3:
            w.end(rng.randrange(1 << 62))
        w.flush()
    data = bytearray(out.getvalue())
    if seed % 5 == 0 and data:  # a flipped byte, and the reader's warnings and skips with it
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    return bytes(data)


def _read(data: bytes, fast: bool) -> tuple[list[tuple], list[str]]:
    warnings: list[str] = []
    mp = pytest.MonkeyPatch()
    with mp.context() as m:
        if not fast:
            m.setattr(pcapng, "epb_scan", lambda buf, pos, big, limit: ([], pos))
        try:
            chunks = [tuple(c) for c in pcapng.read(io.BytesIO(data), warnings.append, "x")]
        except Exception as e:  # a CaptureError: the same on both paths
            chunks = [("error", str(e))]
    return chunks, warnings


@SETTINGS
@given(st.integers(0, 2**32))
def test_pcapng_runs_give_what_block_by_block_gives(seed):
    data = _pcapng(seed)
    assert _read(data, True) == _read(data, False)


def test_pcapng_run_stops_at_a_packet_it_cannot_take():
    """A packet on an undescribed interface in the middle of a run: the ones before it come from
    the run, it is warned about with its own offset, and the run goes on after it."""
    out = io.BytesIO()
    w = PcapngWriter(out, ["bus"])
    rng = random.Random(7)
    for i in range(10):
        w.packet(3 if i == 5 else 0, 1_000 * i, _frame(rng))
    w.flush()
    fast, slow = _read(out.getvalue(), True), _read(out.getvalue(), False)
    assert fast == slow
    assert len(fast[0]) == 9 and len(fast[1]) == 1 and "interface 3" in fast[1][0]


@SETTINGS
@given(st.sampled_from(FLAT), st.binary(min_size=64, max_size=64), st.booleans())
def test_json_templates_give_what_the_encoder_gives(spec, noise, bad_checksum):
    content = noise[: spec.flat[0].size]
    raw = bytearray(envelope(spec.kind, spec.cmd_id, content))
    if bad_checksum:
        raw[-1] ^= 0x55
    [frame] = framing.split([Chunk(5, bytes(raw))])
    assert isinstance(frame, Frame) and frame.checksum_ok is not bad_checksum
    d = dissect(frame)
    assert d.malformed is None  # so the template is what writes it, not the encoder it falls back on
    assert _tail(d) == _dumps(body(d))[1:-1]


GOLDEN = ["polling.pcapng", "misbehaving.pcapng", "noisy.bin", "document-examples.txt"]


@pytest.fixture(scope="module")
def core_envs() -> list[dict[str, str]]:
    """The environments of the compiled core and of the pure-Python path, each checked to be
    the one it is (else the comparison would be of one core with itself)."""
    if importlib.util.find_spec("analyzer._core") is None:
        pytest.skip("the compiled core is not built here")
    envs = []
    for pure, core in (("0", "compiled core"), ("1", "pure-Python core")):
        env = {**os.environ, "SERVOSHARK_PURE": pure}
        version = subprocess.run([sys.executable, "-m", "analyzer", "--version"], cwd=ROOT, capture_output=True,
                                 text=True, env=env, check=True, timeout=60).stdout
        assert version.endswith(f"({core})\n"), version
        envs.append(env)
    return envs


@pytest.mark.parametrize("command", [["decode", "--format", "jsonl"], ["check", "--format", "json"]])
@pytest.mark.parametrize("name", GOLDEN)
def test_both_cores_give_the_same_output(name, command, core_envs):
    path = ROOT / "captures" / name
    if not path.exists():
        pytest.fail(f"golden capture {name} is missing")
    outs = []
    for env in core_envs:
        p = subprocess.run([sys.executable, "-m", "analyzer", command[0], str(path), *command[1:]],
                           cwd=ROOT, capture_output=True, env=env, timeout=300)
        assert p.returncode in (0, 1), p.stderr
        outs.append((p.returncode, p.stdout, p.stderr))
    assert outs[0] == outs[1]
    assert outs[0][1]  # something was written


def test_struct_layouts_are_the_wire_layouts():
    """A flat layout's struct is its construct's: the template fills fields in its order."""
    for spec in FLAT:
        st_, names = spec.flat
        assert st_.size == struct.calcsize(st_.format)
        assert tuple(names) == tuple(sc.name for sc in spec.struct.subcons)
