"""`export PORT --foxglove-ws`: a live bus served over Foxglove's WebSocket protocol, read by a client on loopback."""
import json
import os
import re
import signal
import struct
import subprocess
import sys
import time

import pytest

from conftest import ROOT, one_error_line
from test_sim import servoshark_sim

pytest.importorskip("foxglove", reason="the foxglove extra is not installed: pip install -e '.[foxglove]'")
websockets_sync = pytest.importorskip("websockets.sync.client", reason="websockets (the test extra) is not installed")

MESSAGE_DATA = 0x01  # the server's binary opcode for a message on a subscription
SCHEMAS = {"/bus/raw": "servoshark.RawChunk", "/bus/frames": "servoshark.Record", "/bus/stats": "servoshark.BusStats",
           "/servo/0/state": "servoshark.ServoState", "/servo/1/state": "servoshark.ServoState"}


def serving_port(proc: subprocess.Popen) -> int:
    """The port the export says it serves on (its first stderr line)."""
    line = proc.stderr.readline().decode()
    found = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
    assert found, line + proc.stderr.read().decode() if proc.poll() is not None else line
    return int(found.group(1))


def test_a_client_on_loopback_sees_the_channels_advertised_and_gets_their_messages(tmp_path):
    with servoshark_sim(tmp_path, "--servos", "0,1", "--master", "polling", "--seed", "5") as sim:
        proc = subprocess.Popen([sys.executable, "-m", "analyzer", "export", sim.sniffer, "--foxglove-ws",
                                 "--port", "0", "--duration", "20"],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            port = serving_port(proc)
            channels, got = {}, {}
            with websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                         open_timeout=10) as ws:
                end = time.monotonic() + 15
                while time.monotonic() < end and not (set(SCHEMAS) <= set(got)):
                    m = ws.recv(timeout=10)
                    if isinstance(m, str):
                        op = json.loads(m)
                        if op["op"] == "advertise":
                            new = {c["id"]: c for c in op["channels"]}
                            channels.update(new)
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": cid, "channelId": cid} for cid in new]}))
                        continue
                    assert m[0] == MESSAGE_DATA
                    sub, log_time = struct.unpack_from("<IQ", m, 1)
                    got.setdefault(channels[sub]["topic"], []).append((log_time, json.loads(m[13:])))
        finally:
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    advertised = {c["topic"]: c for c in channels.values()}
    for topic, schema in SCHEMAS.items():
        assert advertised[topic]["schemaName"] == schema and advertised[topic]["encoding"] == "json"
        assert advertised[topic]["schemaEncoding"] == "jsonschema"
        assert json.loads(advertised[topic]["schema"])["title"] == schema
    frames = [m for _, m in got["/bus/frames"]]
    assert all(m["type"] in ("frame", "junk") for m in frames)
    assert all(abs(t - m["t"] * 1e9) < 1000 for t, m in got["/bus/frames"])  # log_time: the first byte, ns
    assert {m["servo_id"] for _, m in got["/servo/1/state"]} == {1}
    assert all(isinstance(m["position_deg"], float) for _, m in got["/servo/0/state"])


def test_a_capture_file_is_refused(cli):
    assert "serves a live port" in one_error_line(cli("export", "captures/polling.pcapng", "--foxglove-ws"))


def test_without_the_extra_the_option_says_how_to_get_it(tmp_path):
    """An import of foxglove that fails, as it does where the extra is not installed."""
    (tmp_path / "foxglove.py").write_text("raise ImportError('no foxglove here')\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    result = subprocess.run([sys.executable, "-m", "analyzer", "export", "captures/polling.pcapng", "--foxglove-ws"],
                            cwd=ROOT, env=env, capture_output=True, timeout=60)
    assert "pip install 'servoshark[foxglove]'" in one_error_line(result)
