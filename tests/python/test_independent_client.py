"""Independent client: the Python `eclipse-zenoh` package and Python protobuf
classes compiled from common/proto (by grpcio-tools' protoc, not our build)
talk to the real `vehicle` binary. Nothing here shares code with the Rust side.
"""
import os
import pathlib
import socket
import subprocess
import sys
import tempfile
import time

import pytest
import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN_DIR = pathlib.Path(os.environ.get("TANDEM_BIN_DIR", ROOT / "target" / "debug"))
VID = "veh-py"


def compile_schemas():
    from grpc_tools import protoc

    out = tempfile.mkdtemp(prefix="tandem-pb-")
    proto_root = ROOT / "common" / "proto"
    rc = protoc.main(["protoc", f"-I{proto_root}", f"--python_out={out}", str(proto_root / "tandem/v1/tandem.proto")])
    assert rc == 0, "protoc failed on common/proto"
    sys.path.insert(0, out)
    from tandem.v1 import tandem_pb2

    return tandem_pb2


pb = compile_schemas()


def free_port():
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
                u.bind(("127.0.0.1", port))
            return port
        except OSError:
            continue


@pytest.fixture(scope="module")
def vehicle():
    exe = BIN_DIR / "vehicle"
    if not exe.exists():
        pytest.fail(f"{exe} missing: run cargo build --bins first")
    port = free_port()
    logs = pathlib.Path(tempfile.mkdtemp(prefix="tandem-py-"))
    proc = subprocess.Popen(
        [str(exe), "run", "--config", "config/vehicle.toml", "--zenoh-config", "config/zenoh/test.json5",
         "--id", VID, "--listen", f"tcp/127.0.0.1:{port}", "--listen", f"udp/127.0.0.1:{port}"],
        cwd=ROOT, stdout=open(logs / "vehicle.stdout", "w"), stderr=open(logs / "vehicle.stderr", "w"),
    )
    conf = zenoh.Config.from_json5(
        '{mode: "peer", connect: {endpoints: ["tcp/127.0.0.1:%d"]}, '
        'scouting: {multicast: {enabled: false}, gossip: {enabled: false}}}' % port
    )
    session = zenoh.open(conf)
    try:
        deadline = time.time() + 20
        while time.time() < deadline and status(session) is None:
            time.sleep(0.1)
        assert status(session) is not None, "vehicle never answered its status queryable"
        yield session
    finally:
        session.close()
        proc.kill()
        proc.wait()


def status(session):
    for reply in session.get(f"tandem/v/{VID}/status", timeout=1.0):
        if reply.ok is not None:
            return pb.Status.FromString(reply.ok.payload.to_bytes())
    return None


def header(source):
    return pb.Header(schema_version=1, stamp_ns=time.time_ns(), source_id=source)


def counter(st, name):
    return next((c.count for c in st.diagnostics.rejected_commands if c.name == name), 0)


def put_cmd(session, **fields):
    cmd = pb.DriveCommand(gear=pb.GEAR_DRIVE, **fields)
    session.put(f"tandem/v/{VID}/control/cmd", cmd.SerializeToString(),
                encoding=zenoh.Encoding("application/protobuf;tandem.v1.DriveCommand"))


def test_state_decodes_from_the_proto_schemas(vehicle):
    got = []
    sub = vehicle.declare_subscriber(f"tandem/v/{VID}/state", lambda s: got.append((str(s.encoding), s.payload.to_bytes())))
    time.sleep(1.0)
    sub.undeclare()
    assert len(got) >= 25, f"expected ~50 state samples in 1 s at 50 Hz, got {len(got)}"
    enc, _ = got[0]
    assert "tandem.v1.VehicleState" in enc, enc
    states = [pb.VehicleState.FromString(p) for _, p in got]
    assert all(s.header.schema_version == 1 and s.header.source_id == VID for s in states)
    assert all(s.mode == pb.MODE_AUTONOMOUS for s in states)
    assert states[-1].route_progress_m > states[0].route_progress_m, "the vehicle drives its route"
    assert states[-1].t_s > states[0].t_s


def test_forged_commands_are_rejected(vehicle):
    before = status(vehicle)
    for seq in range(1, 51):
        put_cmd(vehicle, header=header("forger"), grant_token=12345, seq=seq, steering_rad=0.4, accel_mps2=2.0)
        time.sleep(0.005)
    time.sleep(0.3)
    after = status(vehicle)
    assert counter(after, "no_grant") - counter(before, "no_grant") == 50
    assert after.diagnostics.commands_applied == before.diagnostics.commands_applied


def test_grant_protocol_and_every_forgery_with_a_live_grant(vehicle):
    req = pb.GrantRequest(header=header("py-rct"), action=pb.GrantRequest.ACTION_ACQUIRE)
    replies = list(vehicle.get(f"tandem/v/{VID}/control/grant", payload=req.SerializeToString(),
                               encoding=zenoh.Encoding("application/protobuf;tandem.v1.GrantRequest"), timeout=2.0))
    reply = pb.GrantReply.FromString(replies[0].ok.payload.to_bytes())
    assert reply.granted and reply.grant_token != 0 and reply.holder == "py-rct", reply
    token = reply.grant_token
    before = status(vehicle)
    put_cmd(vehicle, header=header("py-rct"), grant_token=token ^ 1, seq=1, steering_rad=0.1)
    put_cmd(vehicle, header=header("intruder"), grant_token=token, seq=2, steering_rad=0.1)
    put_cmd(vehicle, header=header("py-rct"), grant_token=token, seq=3, steering_rad=0.1)  # valid
    time.sleep(0.05)
    put_cmd(vehicle, header=header("py-rct"), grant_token=token, seq=3, steering_rad=0.1)  # replay
    put_cmd(vehicle, header=header("py-rct"), grant_token=token, seq=4, steering_rad=5.0)  # out of range
    old = header("py-rct")
    old.stamp_ns -= 2_000_000_000
    put_cmd(vehicle, header=old, grant_token=token, seq=5, steering_rad=0.1)  # too old
    time.sleep(0.3)
    after = status(vehicle)
    for reason in ["bad_token", "not_grant_holder", "stale_sequence", "out_of_range", "too_old"]:
        assert counter(after, reason) - counter(before, reason) == 1, reason
    assert after.diagnostics.commands_applied - before.diagnostics.commands_applied == 1
    # No more commands: the deadman stops the vehicle.
    time.sleep(1.0)
    st = status(vehicle)
    assert st.state.mode == pb.MODE_SAFE_STOP


def test_diagnostics_are_published_at_1_hz(vehicle):
    got = []
    sub = vehicle.declare_subscriber(f"tandem/v/{VID}/diag", lambda s: got.append(s.payload.to_bytes()))
    time.sleep(2.6)
    sub.undeclare()
    assert 2 <= len(got) <= 4, f"expected 2-3 diagnostics samples in 2.6 s, got {len(got)}"
    d = pb.Diagnostics.FromString(got[-1])
    names = {c.name for c in d.rejected_commands}
    assert {"no_grant", "not_grant_holder", "bad_token", "stale_sequence", "too_old", "out_of_range"} <= names
    assert d.uptime_s > 0 and d.command_latency is not None
