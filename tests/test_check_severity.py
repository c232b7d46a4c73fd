"""`check --min-severity` and `--rule`: choosing which findings count."""
import json

from analyzer.options import SEVERITIES
from analyzer.rules import RULES

from conftest import junit_xml, one_error_line

NOISY = "captures/noisy.bin"
COMPLIANT = "captures/compliant.pcapng"


def report(cli, capture, *extra):
    result = cli("check", capture, "--format", "json", *extra)
    assert result.returncode in (0, 1), result.stderr
    return result.returncode, json.loads(result.stdout)


def test_findings_below_min_severity_do_not_count(cli):
    _, everything = report(cli, NOISY)
    for level in SEVERITIES:
        code, doc = report(cli, NOISY, "--min-severity", level)
        kept = [f for f in everything["findings"] if SEVERITIES.index(f["severity"]) >= SEVERITIES.index(level)]
        assert doc["findings"] == kept
        assert all(SEVERITIES.index(RULES[r].severity) >= SEVERITIES.index(level) for r in doc["rules"])
        assert {s: n for s, n in doc["counts"].items() if n} == {
            s: n for s, n in everything["counts"].items() if n and SEVERITIES.index(s) >= SEVERITIES.index(level)}
    assert any(f["severity"] == "info" for f in everything["findings"])


def test_min_severity_decides_the_exit(cli):
    # compliant.pcapng: only config.changed, which is info.
    assert cli("check", COMPLIANT, "--fail-on", "info").returncode == 1
    assert cli("check", COMPLIANT, "--fail-on", "info", "--min-severity", "warning").returncode == 0
    # A rule raised to error counts again.
    assert cli("check", COMPLIANT, "--min-severity", "error", "--rule", "config.changed=error").returncode == 1


def test_min_severity_with_rules_off(cli):
    errors = sorted({f["rule"] for f in report(cli, NOISY)[1]["findings"] if f["severity"] == "error"})
    off = [a for rid in errors for a in ("--rule", f"{rid}=off")]
    code, doc = report(cli, NOISY, "--min-severity", "error", *off)
    assert code == 0 and doc["findings"] == [] and doc["result"] == "pass"


def test_junit_has_only_the_rules_that_count(cli):
    result = cli("check", NOISY, "--format", "junit", "--min-severity", "warning")
    names = {c.get("name") for c in junit_xml(result.stdout).iter("testcase")}
    assert names and all(RULES[n].severity != "info" for n in names)


def test_text_counts(cli):
    c = report(cli, NOISY)[1]["counts"]
    assert c["info"] > 0
    out = cli("check", NOISY, "--min-severity", "warning").stdout.decode().splitlines()
    assert out[-1] == (f"{c['error']} errors, {c['warning']} warnings, 0 info; fail-on error: FAIL; "
                       f"{c['info']} findings below warning left out (--min-severity)")
    assert not any(ln.startswith("info ") for ln in out)


def test_bad_level(cli):
    assert "invalid choice" in one_error_line(cli("check", NOISY, "--min-severity", "loud"))


def test_what_min_severity_leaves_out_is_said(cli):
    _, everything = report(cli, NOISY)
    below = sum(1 for f in everything["findings"] if f["severity"] != "error")
    assert below > 0
    _, doc = report(cli, NOISY, "--min-severity", "error")
    assert (doc["min_severity"], doc["left_out"]) == ("error", below)
    assert report(cli, NOISY)[1]["left_out"] == 0
    text = cli("check", NOISY, "--min-severity", "error").stdout.decode().splitlines()[-1]
    assert text.endswith(f"; {below} findings below error left out (--min-severity)"), text
    assert "left out" not in cli("check", NOISY).stdout.decode()
    props = {p.get("name"): p.get("value") for p in
             junit_xml(cli("check", NOISY, "--format", "junit", "--min-severity", "error").stdout).iter("property")}
    assert (props["min_severity"], props["left_out"]) == ("error", str(below))
