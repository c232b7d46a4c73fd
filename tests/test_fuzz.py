"""The fuzz targets in the default run: every corpus input replayed (each crash the long
runs found is one of them), and a short hypothesis run per target."""
from __future__ import annotations

import pytest
from fuzz.targets import TARGETS, TOKENS, corpus
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

REPLAYS = [(name, path) for name in TARGETS for path in corpus(name)]


def test_every_target_has_a_corpus():
    assert all(corpus(name) for name in TARGETS)


@pytest.mark.parametrize(("name", "path"), REPLAYS, ids=[f"{name}/{path.name}" for name, path in REPLAYS])
def test_corpus_replays(name, path):
    TARGETS[name](path.read_bytes())


def _inputs(name: str):
    """Random bytes, and random bytes around the target's own tokens and corpus."""
    seeds = [path.read_bytes() for path in corpus(name)]
    pieces = st.one_of(st.binary(max_size=16), st.sampled_from(TOKENS[name]))
    built = st.lists(pieces, max_size=24).map(b"".join)
    spliced = st.tuples(st.sampled_from(seeds), st.integers(0, 4096), built).map(
        lambda s: s[0][: s[1]] + s[2] + s[0][s[1]:])
    return st.one_of(st.binary(max_size=512), built, spliced)


@pytest.mark.parametrize("name", list(TARGETS))
def test_short_hypothesis_run(name):
    # derandomized: the same examples every run, so a run in CI is repeatable
    @settings(max_examples=40, deadline=None, database=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_inputs(name))
    def run(data: bytes) -> None:
        TARGETS[name](data)

    run()
