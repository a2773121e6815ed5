"""python-can as an independent live peer on our UDP CAN bus.

python-can's `udp_multicast` interface and our `vehicle can send` / `vehicle
can dump` exchange Movebox frames over the same multicast group, each side
decoding the other's frames with its own code (cantools on the Python side,
our DBC codec on ours) and checking the checksums.

python-can joins the group on whatever interface the routing table picks
and sends without choosing one, so on a normal host its datagrams would
follow the default route. The test therefore runs both peers inside a
network namespace it creates, with only `lo` and a multicast route to it,
and deletes the namespace afterwards. It skips with a message when it is not
root, `ip netns` is unavailable, or python-can/msgpack/cantools are missing.
"""
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "config" / "dbc" / "movebox.dbc"
GROUP = "239.74.163.2"
PORT = 43300 + os.getpid() % 500

for mod, pin in [("can", "python-can==4.6.1"), ("msgpack", "msgpack==1.1.0"), ("cantools", "cantools==45.1.0")]:
    try:
        __import__(mod)
    except ImportError as e:
        pytest.skip(f"python package {mod} not importable ({e}); pip install {pin}", allow_module_level=True)

import cantools  # noqa: E402


def vehicle_bin():
    d = os.environ.get("TANDEM_BIN_DIR") or os.path.join(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"), "debug")
    return str(pathlib.Path(d) / "vehicle")


@pytest.fixture
def netns():
    if os.geteuid() != 0:
        pytest.skip("needs root to create a network namespace")
    if shutil.which("ip") is None:
        pytest.skip("needs the ip command (iproute2) for a network namespace")
    name = f"tandem-can-{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot create a network namespace: {r.stderr.strip()}")
    try:
        for cmd in (["link", "set", "lo", "up"], ["route", "add", "224.0.0.0/4", "dev", "lo"]):
            subprocess.run(["ip", "-n", name] + cmd, check=True, capture_output=True)
        yield name
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


def in_ns(ns, args, **kw):
    return subprocess.Popen(["ip", "netns", "exec", ns] + args, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def checksum(frame_id, data):
    # The Movebox checksum (config/dbc/movebox.dbc): id bytes + length + data[0..7], mod 256.
    return ((frame_id & 0xFF) + (frame_id >> 8) + len(data) + sum(data[:7])) & 0xFF


RECEIVER = """
import can, json, sys, time
bus = can.Bus(interface="udp_multicast", channel="{group}", port={port})
print("ready", flush=True)
got, end = [], time.time() + 8
while time.time() < end and len(got) < 5:
    m = bus.recv(0.2)
    if m is not None and m.arbitration_id == 0x200:
        got.append({{"id": m.arbitration_id, "data": bytes(m.data).hex()}})
print(json.dumps(got), flush=True)
bus.shutdown()
"""

SENDER = """
import can, sys, time
bus = can.Bus(interface="udp_multicast", channel="{group}", port={port})
time.sleep(1.0)
for hexdata in sys.argv[1:]:
    bus.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes.fromhex(hexdata)))
    time.sleep(0.05)
bus.shutdown()
"""


def test_python_can_receives_what_vehicle_can_send_sends(netns):
    db = cantools.database.load_file(str(DBC))
    rx = in_ns(netns, [sys.executable, "-c", RECEIVER.format(group=GROUP, port=PORT)])
    assert rx.stdout.readline().strip() == "ready", rx.stderr.read()
    send = subprocess.run(
        ["ip", "netns", "exec", netns, vehicle_bin(), "can", "send", "MB_STATUS", "CONTROL_MODE=1", "GEAR=4",
         "STEER_ENABLED=1", "--bus", f"udp:{PORT}", "--repeat", "5", "--period-ms", "20"],
        cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert send.returncode == 0, send.stderr
    out, err = rx.communicate(timeout=30)
    frames = json.loads(out.strip().splitlines()[-1])
    assert len(frames) == 5, f"python-can received {len(frames)} of 5 frames: {err}"
    for k, f in enumerate(frames):
        data = bytes.fromhex(f["data"])
        sig = db.decode_message(f["id"], data)
        assert sig["CONTROL_MODE"] in (1, "AUTONOMOUS"), sig
        assert sig["GEAR"] in (4, "DRIVE"), sig
        assert sig["STATUS_ALIVE"] == k, sig
        assert data[7] == checksum(f["id"], data), f"checksum of {f['data']}"
    print(f"python-can {__import__('can').__version__} received and cantools decoded {len(frames)} frames "
          "sent by vehicle can send")


def test_vehicle_can_dump_decodes_what_python_can_sends(netns):
    db = cantools.database.load_file(str(DBC))
    msg = db.get_message_by_name("MB_STEER_CMD")
    payloads = []
    for alive in range(3):
        data = bytearray(msg.encode({"STEER_ENABLE": 1, "STEER_MODE": 0, "STEER_ANGLE_TARGET": 0.1,
                                     "STEER_RATE_LIMIT": 0.6, "STEER_ALIVE": alive, "STEER_CHECKSUM": 0}))
        data[7] = checksum(msg.frame_id, data)
        payloads.append(bytes(data).hex())
    dump = in_ns(netns, [vehicle_bin(), "can", "dump", "--bus", f"udp:{PORT}", "--count", "3",
                         "--duration-s", "10"])
    time.sleep(0.3)
    tx = subprocess.run(["ip", "netns", "exec", netns, sys.executable, "-c",
                         SENDER.format(group=GROUP, port=PORT)] + payloads,
                        cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert tx.returncode == 0, tx.stderr
    out, err = dump.communicate(timeout=30)
    lines = [line for line in out.splitlines() if "MB_STEER_CMD" in line]
    assert len(lines) == 3, f"vehicle can dump decoded {len(lines)} of 3 frames:\n{out}\n{err}"
    for k, line in enumerate(lines):
        assert "STEER_ANGLE_TARGET=0.1 " in line and f"STEER_ALIVE={k} " in line, line
        assert "CHECKSUM MISMATCH" not in line, line
    print(f"vehicle can dump decoded {len(lines)} frames sent by python-can")
