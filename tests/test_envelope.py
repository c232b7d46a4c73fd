"""The packet envelope is stated once (dissectors/envelope.py); everything else takes it from there."""
import io
import re
import tokenize

from dissectors import envelope as env
from dissectors.envelope import c_header, checksum

from conftest import ROOT

CODE = [p for d in ("analyzer", "dissectors") for p in sorted((ROOT / d).rglob("*.py"))
        if p.name != "envelope.py"]
HEADER_BYTES = re.compile(rb"\\x12\\x4c|\\x05\\x1c", re.IGNORECASE)
CHECKSUM = re.compile(r"sum\([^()]*\)\s*(&\s*0xff|%\s*256)|%\s*256\b", re.IGNORECASE)


def _code(path) -> str:
    """The source without comments and docstrings: what runs."""
    out = []
    tokens = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
    prev = tokenize.INDENT
    for tok in tokens:
        if tok.type == tokenize.COMMENT:
            continue
        if tok.type == tokenize.STRING and prev in (tokenize.INDENT, tokenize.NEWLINE, tokenize.NL, tokenize.DEDENT):
            prev = tok.type
            continue  # a docstring
        out.append(tok.string)
        if tok.type not in (tokenize.NL, tokenize.COMMENT):
            prev = tok.type
    return " ".join(out)


def test_the_c_header_is_what_the_envelope_writes():
    assert (ROOT / "analyzer" / "_envelope.h").read_text() == c_header()


def test_no_code_but_the_envelope_spells_out_the_headers_or_the_checksum():
    for path in CODE:
        code = _code(path)
        assert not HEADER_BYTES.search(code.encode()), path
        assert not CHECKSUM.search(code), path
    c = (ROOT / "analyzer" / "_core.c").read_text()
    assert not re.search(r"0x(12|4C|05|1C)\b|& 0xFF\b|% 256", c, re.IGNORECASE)
    assert '#include "_envelope.h"' in c


def test_the_generated_lua_takes_the_envelope():
    from analyzer.output.lua import generate

    lua = generate()
    assert f"local HEADER2 = {{[{env.COMMAND_HEADER[0]}] = {env.COMMAND_HEADER[1]}, " \
           f"[{env.RESPONSE_HEADER[0]}] = {env.RESPONSE_HEADER[1]}}}" in lua
    assert f"local EXTENDED, MODULUS = {env.EXTENDED}, {env.MODULUS}" in lua
    assert "% 256" not in lua


def test_the_checksum_is_the_document_example():
    # Section 3's ping of servo 1: 12 4C 01 01 01, checksum 0x61.
    assert checksum(bytes.fromhex("124c010101")) == 0x61
    assert env.envelope(env.COMMAND, 1, b"\x01") == bytes.fromhex("124c01010161")
