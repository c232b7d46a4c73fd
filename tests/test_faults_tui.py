"""`servoshark view` under faults, in a real terminal (tmux): a capture that grows while the view
reads it, the view's own write (w) read back, and a SIGINT from outside, which quits as q does.

No assertion is on time: each wait is for a condition, with a deadline far beyond it."""
import os
import signal
import subprocess
from pathlib import Path

from analyzer.sources import open_capture

from test_faults import appended_in_steps, growing, until
from test_tui_live import Tmux, tmux

WAIT_S = 30


def records_shown(t: Tmux, count: int) -> None:
    t.wait_for(f"| {count:,} record{'s' if count != 1 else ''} |", timeout=WAIT_S)


def view_pid(t: Tmux) -> int:
    pids = [p for p in t.pids() if "analyzer" in Path(f"/proc/{p}/cmdline").read_text()]
    assert len(pids) == 1, pids
    return pids[0]


@tmux
def test_view_follow_shows_each_appended_frame_once_in_order_and_quits_at_sigint(tmp_path):
    head, rest, ends, frames = growing("pcapng", cycles=5)  # 30 frames
    path = tmp_path / "growing.pcapng"
    f = open(path, "wb", buffering=0)
    f.write(head)
    t = Tmux(f"view --follow {path}")
    try:
        records_shown(t, 0)
        done = 0
        cuts = appended_in_steps(rest, seed=1)
        for i, cut in enumerate(cuts):
            f.write(rest[done:cut])
            done = cut
            if i % 10 == 9 or cut == len(rest):  # now and then, until what was appended shows
                records_shown(t, sum(end <= done for end in ends))
        until(lambda: any(line.startswith("     30 ") for line in t.screen().splitlines()),
              "the list follows to the last frame")
        # The view's own pcapng of what it shows: each frame once, in order.
        written = tmp_path / "shown.pcapng"
        t.keys("w")
        t.wait_for("growing-all.pcapng", timeout=WAIT_S)  # the name offered, in the focused input
        t.keys("C-u")
        until(lambda: "growing-all.pcapng" not in t.screen(), "the name offered was cleared")
        subprocess.run(["tmux", "send-keys", "-t", t.name, "-l", str(written)], check=True)
        t.wait_for("shown.pcapng", timeout=WAIT_S)  # the end of it, where the input shows it
        t.keys("Enter")
        t.wait_for("wrote 30 frames", timeout=WAIT_S)
        with open_capture(str(written)) as capture:
            assert [c.data for c in capture.chunks] == frames
        os.kill(view_pid(t), signal.SIGINT)
        screen = t.wait_for("EXIT 0", timeout=WAIT_S)
        assert "Traceback" not in screen and "Error" not in screen
    finally:
        t.close()
        f.close()
