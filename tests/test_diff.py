"""`servoshark diff`: equal traffic however it was read or stored, and every kind of difference, in every format."""
import gc
import json
import random
from array import array
from difflib import SequenceMatcher

import pytest

from analyzer.analysis import analyze
from analyzer.diff import Builder, Side, align, compare, transactions
from analyzer.model import Chunk, Event
from analyzer.pipeline import char_ns, decode
from analyzer.sources import open_capture
from analyzer.sources.pcapng import PcapngWriter
from analyzer.synth import polling
from dissectors import build

from conftest import ROOT, junit_xml, one_error_line

GOLDEN = "captures/polling.pcapng"
CHAR = char_ns(115200)


def golden_chunks() -> list[Chunk]:
    """polling.pcapng: one chunk per frame, stamped at its last byte."""
    return list(open_capture(str(ROOT / GOLDEN)).chunks)


def write_pcapng(path, chunks) -> str:
    with open(path, "wb") as f:
        w = PcapngWriter(f, ["ttyUSB0"])
        for c in chunks:
            w.write(c)
    return str(path)


def byte_times(chunks) -> list[tuple[int, int]]:
    """(time, byte) of every byte, placed as the splitter places them: one character apart before the stamp."""
    out = []
    for c in chunks:
        out += [(c.t_ns - (len(c.data) - 1 - i) * CHAR, b) for i, b in enumerate(c.data)]
    return out


def stamp(t_ns: int) -> str:
    return f"{t_ns // 10**9}.{t_ns % 10**9:09d}"


# -- equal ------------------------------------------------------------------
def as_hex_text(tmp_path, chunks):
    path = tmp_path / "same.txt"
    # A line's stamp is the time of its first byte.
    path.write_text("".join(f"{stamp(c.t_ns - (len(c.data) - 1) * CHAR)} {c.data.hex(' ')}\n" for c in chunks))
    return str(path)


def as_raw(tmp_path, chunks):
    path = tmp_path / "same.bin"
    path.write_bytes(b"".join(c.data for c in chunks))
    return str(path)


def rechunked(tmp_path, chunks):
    """The same bytes at the same times, each frame read in pieces of 1 to 5 bytes.

    A read never spans a silence: the splitter places a read's bytes one character apart.
    """
    rng = random.Random(5)
    out = []
    for c in chunks:
        times = byte_times([c])
        i = 0
        while i < len(times):
            part = times[i : i + rng.randint(1, 5)]
            out.append(Chunk(part[-1][0], bytes(b for _, b in part)))
            i += len(part)
    return write_pcapng(tmp_path / "rechunked.pcapng", out)


def shifted(tmp_path, chunks):
    """Recorded 3 h 25 min later."""
    return write_pcapng(tmp_path / "later.pcapng", [c._replace(t_ns=c.t_ns + 12_300 * 10**9) for c in chunks])


@pytest.mark.parametrize("variant", [as_hex_text, as_raw, rechunked, shifted], ids=lambda f: f.__name__)
def test_the_same_traffic_is_equal(cli, tmp_path, variant):
    new = variant(tmp_path, golden_chunks())
    result = cli("diff", GOLDEN, new)
    out = result.stdout.decode()
    assert result.returncode == 0, out + result.stderr.decode()
    assert out.splitlines()[-1] == "equal: 30 transactions match"
    result = cli("diff", GOLDEN, new, "--format", "json")
    doc = json.loads(result.stdout)
    assert result.returncode == 0 and doc["result"] == "equal" and doc["differences"] == []
    # Timing is compared wherever both have times: a raw file has none.
    assert doc["timing"] == ("not compared: new has no times" if variant is as_raw else "compared")


def test_rechunked_cuts_frames_into_reads(tmp_path):
    chunks = list(open_capture(rechunked(tmp_path, golden_chunks())).chunks)
    assert len(chunks) > 3 * len(golden_chunks())


# -- differences -------------------------------------------------------------
# polling.pcapng: per cycle and servo a command and its answer; cycle 1 is read_position (chunks 6-11).
POSITION_ANSWER = 7  # read_position's answer from servo 0: frame 8


def changed_field(chunks):
    old = chunks[POSITION_ANSWER]
    chunks[POSITION_ANSWER] = old._replace(data=build("response", "read_position", servo_id=0, position=150))
    return chunks


def dropped_answer(chunks):
    del chunks[-1]  # the last poll's answer: read_position from servo 2
    return chunks


def extra_command(chunks):
    # A ping to servo 9 between two polls; nobody answers it.
    ping = build("command", "ping", servo_id=9)
    chunks.insert(8, Chunk(chunks[7].t_ns + 3_000_000, ping))
    return chunks


def slow_answer(chunks):
    old = chunks[POSITION_ANSWER]
    chunks[POSITION_ANSWER] = old._replace(t_ns=old.t_ns + 2_000_000)  # 0.4 ms -> 2.4 ms
    return chunks


def early_command(chunks):
    # read_position to servo 1 and its answer 3 ms early: 4 ms after the command before.
    for k in (8, 9):
        chunks[k] = chunks[k]._replace(t_ns=chunks[k].t_ns - 3_000_000)
    return chunks


EXPECTED = {
    # variant: the differences, each (kind, golden frames, new frames, transaction, changes as (name, golden, new))
    changed_field: [("changed", [7, 8], [7, 8], "read_position servo 0", [("answer.position_deg", -60.2, 15.0)])],
    # At the end of the capture: the answer was not due yet, and analysis says so.
    dropped_answer: [("changed", [59, 60], [59], "read_position servo 2",
                      [("answers", 1, 0), ("finding", None, "capture.edge")])],
    # The poll after the ping comes 2.9 ms after it: that is a finding of the new capture too.
    extra_command: [("added", [], [9], "ping servo 9", []),
                    ("changed", [9, 10], [10, 11], "read_position servo 1",
                     [("finding", None, "timing.command_interval")])],
    slow_answer: [("changed", [7, 8], [7, 8], "read_position servo 0", [("answer.latency_ms", 0.4, 2.4)])],
    early_command: [("changed", [9, 10], [9, 10], "read_position servo 1",
                     [("finding", None, "timing.command_interval"), ("interval_ms", 7.0, 4.0)]),
                    ("changed", [11, 12], [11, 12], "read_position servo 2", [("interval_ms", 7.0, 10.0)])],
}
VARIANTS = list(EXPECTED)
TEXT = {  # the change lines of the text
    changed_field: ["answer.position -60.2° -> 15.0°"],
    dropped_answer: ["answers 1 -> 0"],
    extra_command: [],
    slow_answer: ["answer.latency 0.400 ms -> 2.400 ms"],
    early_command: ["interval 7.000 ms -> 4.000 ms", "interval 7.000 ms -> 10.000 ms"],
}


def differing(tmp_path, variant) -> str:
    return write_pcapng(tmp_path / f"{variant.__name__}.pcapng", variant(golden_chunks()))


def test_golden_position_is_what_the_expectation_says(cli):
    rec = [json.loads(x) for x in cli("decode", GOLDEN, "--format", "jsonl").stdout.splitlines()][7]
    assert (rec["n"], rec["cmd"], rec["servo"], rec["units"]["position_deg"]) == (8, "read_position", 0, -60.2)


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda f: f.__name__)
def test_json_names_each_difference(cli, tmp_path, variant):
    result = cli("diff", GOLDEN, differing(tmp_path, variant), "--format", "json")
    assert result.returncode == 1, result.stderr
    doc = json.loads(result.stdout)
    assert doc["result"] == "differ"
    got = [(d["kind"], d["golden"], d["new"], d["transaction"],
            [(c["name"], c["golden"], c["new"]) for c in d.get("changes", [])]) for d in doc["differences"]]
    assert got == EXPECTED[variant]
    assert sum(doc["counts"].values()) == len(got)


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda f: f.__name__)
def test_text_reads_like_a_review(cli, tmp_path, variant):
    result = cli("diff", GOLDEN, differing(tmp_path, variant))
    assert result.returncode == 1, result.stderr
    lines = result.stdout.decode().splitlines()
    heads = [ln for ln in lines if ln.startswith(("changed", "missing", "added"))]
    assert len(heads) == len(EXPECTED[variant])
    for head, (kind, golden, new, what, changes) in zip(heads, EXPECTED[variant], strict=True):
        assert head.split()[:5] == [kind, "golden", ",".join(map(str, golden)) or "-", "new",
                                    ",".join(map(str, new))]
        assert what in head
        for name, _a, b in changes:
            if name == "finding":
                assert any(ln.startswith(f"         finding appeared: {b} (") for ln in lines), lines
    # Values and times as decode words them, never a float's str().
    assert [ln.strip() for ln in lines if "->" in ln] == TEXT[variant]
    n = len(EXPECTED[variant])
    assert lines[-1].startswith(f"{n} difference{'s' if n > 1 else ''}: ")


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda f: f.__name__)
def test_junit_fails_the_transactions_that_differ(cli, tmp_path, variant):
    result = cli("diff", GOLDEN, differing(tmp_path, variant), "--format", "junit")
    assert result.returncode == 1, result.stderr
    suite = junit_xml(result.stdout).find("testsuite")
    failures = [(case.get("name"), f.get("type")) for case in suite.iter("testcase") for f in case.findall("failure")]
    assert sorted(failures) == sorted({(what, kind) for kind, _, _, what, _ in EXPECTED[variant]})
    assert suite.get("failures") == str(len(failures))
    assert int(suite.get("tests")) == len(list(suite.iter("testcase"))) >= 6  # data_monitor, read_position x 3 servos


def test_equal_junit_passes_every_case(cli):
    result = cli("diff", GOLDEN, GOLDEN, "--format", "junit")
    suite = junit_xml(result.stdout).find("testsuite")
    assert result.returncode == 0 and suite.get("failures") == "0"
    assert {c.get("name") for c in suite.iter("testcase")} == {
        f"{cmd} servo {s}" for cmd in ("data_monitor", "read_position") for s in (0, 1, 2)}


def test_tolerance_and_no_timing(cli, tmp_path):
    new = differing(tmp_path, slow_answer)
    assert cli("diff", GOLDEN, new, "--time-tolerance", "2.5ms").returncode == 0
    assert cli("diff", GOLDEN, new, "--time-tolerance", "1.9").returncode == 1
    assert cli("diff", GOLDEN, new, "--no-timing").returncode == 0
    early = differing(tmp_path, early_command)
    # --no-timing leaves out the timing findings too, not only the intervals.
    assert cli("diff", GOLDEN, early, "--no-timing").returncode == 0


def test_ignore_a_field(cli, tmp_path):
    new = differing(tmp_path, changed_field)
    assert cli("diff", GOLDEN, new, "--ignore", "position").returncode == 0
    assert cli("diff", GOLDEN, new, "--ignore", "position_deg").returncode == 0
    assert cli("diff", GOLDEN, new, "--ignore", "voltage").returncode == 1


def test_bad_input_is_one_error_line(cli, tmp_path):
    assert "no such file" in one_error_line(cli("diff", GOLDEN, str(tmp_path / "nope.pcapng")))
    assert "did you mean 'position'" in one_error_line(cli("diff", GOLDEN, GOLDEN, "--ignore", "positon"))
    assert "not a time" in one_error_line(cli("diff", GOLDEN, GOLDEN, "--time-tolerance", "soon"))
    assert "standard input" in one_error_line(cli("diff", "-", "-"))


def test_stdin_as_new(cli):
    data = (ROOT / GOLDEN).read_bytes()
    assert cli("diff", GOLDEN, "-", input=data).returncode == 0


# -- the library ---------------------------------------------------------------
def side_of(chunks) -> Side:
    return transactions(analyze(decode(chunks)), Side("estimated"))


def test_a_long_capture_with_differences_far_apart():
    """Windows of alignment: differences 5000 transactions apart are each found, and only they."""
    chunks = list(polling((0, 1, 2), cycles=4000))  # 12,000 transactions
    changed = list(chunks)
    for k in (1001, 11001, 20001):  # answers: make them say another position
        frame = changed[k].data
        servo = frame[4]
        name = "data_monitor" if frame[2] == 0x16 else "read_position"
        fields = dict(servo_id=servo, position=1234)
        if name == "data_monitor":
            fields.update(voltage=7000, current=0, power=0, temperature=1800, status=0, turns=0)
        changed[k] = changed[k]._replace(data=build("response", name, **fields))
    a, b = side_of(chunks), side_of(changed)
    differences = list(compare(a, b))
    assert [d.golden for d in differences] == [[1001, 1002], [11001, 11002], [20001, 20002]]
    assert {d.kind for d in differences} == {"changed"}


def test_align_covers_both_sequences_with_true_matches():
    rng = random.Random(3)
    for _ in range(50):
        a = array("q", (rng.randrange(4) for _ in range(rng.randrange(0, 300))))
        b = array("q", a)
        for _ in range(rng.randrange(0, 6)):
            op, at = rng.randrange(3), rng.randrange(len(b) + 1)
            if op == 0:
                b.insert(at, 9)
            elif op == 1 and at < len(b):
                del b[at]
            elif at < len(b):
                b[at] = 8
        ops = list(align(a, b, window=40))
        i = j = 0
        for tag, a0, a1, b0, b1 in ops:
            assert (a0, b0) == (i, j)
            if tag == "equal":
                assert a[a0:a1] == b[b0:b1]
            i, j = a1, b1
        assert (i, j) == (len(a), len(b))
        # Never worse than twice difflib's own count of unmatched elements.
        ours = sum(a1 - a0 for tag, a0, a1, _, _ in ops if tag != "equal")
        full = sum(a1 - a0 for tag, a0, a1, _, _ in SequenceMatcher(None, a, b, autojunk=False).get_opcodes()
                   if tag != "equal")
        assert ours <= 2 * full + 2


def test_no_event_is_kept():
    def events():
        yield from analyze(decode(polling((0, 1, 2), cycles=300)))
        gc.collect()
        alive.append(sum(isinstance(o, Event) for o in gc.get_objects()))

    alive: list[int] = []
    builder = Builder(Side("estimated"))
    for ev in events():
        builder.add(ev)
        del ev
    side = builder.finish()
    assert len(side) == 900
    assert alive == [0]


def test_swapped_the_other_way_round(cli, tmp_path):
    """New against golden: what was added is missing, what appeared has cleared."""
    def only(variant):
        result = cli("diff", differing(tmp_path, variant), GOLDEN, "--format", "json")
        assert result.returncode == 1, result.stderr
        return json.loads(result.stdout)["differences"]

    [missing, _] = only(extra_command)
    assert (missing["kind"], missing["golden"], missing["new"], missing["transaction"]) == (
        "missing", [9], [], "ping servo 9")
    [changed] = only(dropped_answer)
    assert [(c["name"], c["golden"], c["new"]) for c in changed["changes"]] == [
        ("answers", 0, 1), ("finding", "capture.edge", None)]
    assert "servo 2's read_position answer" in changed["changes"][1]["message"]


def test_a_timing_finding_differs_only_when_its_time_moved(cli, tmp_path):
    # read_position to servo 1 and its answer 0.6 ms late: 7.6 ms after the command before, past
    # --interval-max 7.5, so a command_interval_slow finding appears though the interval moved less than 1 ms.
    chunks = golden_chunks()
    for k in (8, 9):
        chunks[k] = chunks[k]._replace(t_ns=chunks[k].t_ns + 600_000)
    new = write_pcapng(tmp_path / "late.pcapng", chunks)
    slow = cli("decode", new, "-Y", "finding", "--interval-max", "7.5").stdout.decode()
    assert "timing.command_interval_slow" in slow  # the finding is there in the new capture alone
    result = cli("diff", GOLDEN, new, "--interval-max", "7.5")
    assert result.returncode == 0, result.stdout.decode()
    result = cli("diff", GOLDEN, new, "--interval-max", "7.5", "--time-tolerance", "0.5ms", "--format", "json")
    got = [[(c["name"], c["golden"], c["new"]) for c in d["changes"]] for d in json.loads(result.stdout)["differences"]]
    assert got == [[("finding", None, "timing.command_interval_slow"), ("interval_ms", 7.0, 7.6)],
                   [("interval_ms", 7.0, 6.4)]]


def read_temperature(tmp_path, name: str, value: int) -> str:
    t = 1_000_000_000
    return write_pcapng(tmp_path / name, [
        Chunk(t, build("command", "read_data", servo_id=1, data_id=4)),
        Chunk(t + 1_000_000, build("response", "read_data", servo_id=1, data_id=4, value=value)),
        Chunk(t + 10_000_000, build("command", "read_data", servo_id=1, data_id=1)),
        Chunk(t + 11_000_000, build("response", "read_data", servo_id=1, data_id=1, value=value * 2))])


def test_ignore_a_data_id_by_its_name(cli, tmp_path):
    golden, new = read_temperature(tmp_path, "a.pcapng", 3056), read_temperature(tmp_path, "b.pcapng", 3048)
    result = cli("diff", golden, new)
    lines = result.stdout.decode().splitlines()
    heads = [ln.split("  ")[-1] for ln in lines if ln.startswith("changed")]
    assert heads == ["read_data temperature servo 1", "read_data voltage servo 1"], lines
    # --ignore temperature: read_data of data_id 4 (temperature) is compared without its value; voltage still is.
    result = cli("diff", golden, new, "--ignore", "temperature", "--format", "json")
    assert [d["transaction"] for d in json.loads(result.stdout)["differences"]] == ["read_data voltage servo 1"]


def test_added_and_missing_in_decodes_words(cli):
    new = "captures/misbehaving.pcapng"
    result = cli("diff", GOLDEN, new)
    lines = result.stdout.decode().splitlines()
    # A missing transaction: decode's line for its command, then for its answer.
    decoded = {int(ln.split()[0]): ln for ln in cli("decode", GOLDEN).stdout.decode().splitlines()}
    answer = decoded[2].split("data_monitor", 1)[1].split(" [answers")[0].strip()
    assert f"missing  golden 1,2    new -      data_monitor servo 0: answer {answer}" in lines, lines
    assert "current=32mA" in answer and "voltage=7.768V" in answer
    # An added one with its findings under it.
    at = lines.index("added    golden -      new 7      read_position servo 1: [bad checksum]; no answer")
    assert lines[at + 1].startswith("         finding: frame.checksum (checksum 0x")
    doc = json.loads(cli("diff", GOLDEN, new, "--format", "json").stdout)
    [bad] = [d for d in doc["differences"] if d["new"] == [7]]
    assert [f["rule"] for f in bad["findings"]] == ["frame.checksum"]


def test_junit_has_one_failure_per_testcase_as_check_has(cli):
    result = cli("diff", GOLDEN, "captures/misbehaving.pcapng", "--format", "junit")
    suite = junit_xml(result.stdout).find("testsuite")
    cases = list(suite.iter("testcase"))
    failed = [c for c in cases if c.findall("failure")]
    assert all(len(c.findall("failure")) == 1 for c in cases if c.findall("failure"))
    assert suite.get("failures") == str(len(failed)) and suite.get("tests") == str(len(cases))
    # Five polls of data_monitor to servo 0 are missing: one failure that lists the five.
    [case] = [c for c in cases if c.get("name") == "data_monitor servo 0"]
    failure = case.find("failure")
    assert failure.get("message") == "missing golden 1,2, new -: data_monitor servo 0 (and 4 more differences)"
    assert failure.text.count("missing golden ") == 5
