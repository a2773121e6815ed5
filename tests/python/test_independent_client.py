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
import threading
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


class Echo:
    """The clock exchange every command and grant request carries: the newest
    state's `clock_t_s` and the time it arrived here (our wall clock)."""

    def __init__(self, session):
        self.last = None
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(f"tandem/v/{VID}/state", self._on)

    def _on(self, sample):
        st = pb.VehicleState.FromString(sample.payload.to_bytes())
        with self.lock:
            self.last = (st, time.time_ns())

    def fields(self):
        with self.lock:
            assert self.last is not None, "no vehicle state received yet"
            st, at = self.last
        return {"echo_clock_t_s": st.clock_t_s, "echo_received_ns": at}

    def state(self):
        with self.lock:
            return self.last[0] if self.last else None


def grant(session, source, action, echo, token=0):
    req = pb.GrantRequest(header=header(source), action=action, grant_token=token, **echo.fields())
    replies = list(session.get(f"tandem/v/{VID}/control/grant", payload=req.SerializeToString(),
                               encoding=zenoh.Encoding("application/protobuf;tandem.v1.GrantRequest"), timeout=2.0))
    return pb.GrantReply.FromString(replies[0].ok.payload.to_bytes())


def refusal_count(st, name):
    return next((c.count for c in st.diagnostics.grant_refusals if c.name == name), 0)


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
    echo = Echo(vehicle)
    time.sleep(0.3)
    req = pb.GrantRequest(header=header("py-rct"), action=pb.GrantRequest.ACTION_ACQUIRE)
    replies = list(vehicle.get(f"tandem/v/{VID}/control/grant", payload=req.SerializeToString(),
                               encoding=zenoh.Encoding("application/protobuf;tandem.v1.GrantRequest"), timeout=2.0))
    reply = pb.GrantReply.FromString(replies[0].ok.payload.to_bytes())
    assert not reply.granted and "clock" in reply.reason, f"granted without a clock exchange: {reply}"
    reply = grant(vehicle, "py-rct", pb.GrantRequest.ACTION_ACQUIRE, echo)
    assert reply.granted and reply.grant_token != 0 and reply.holder == "py-rct", reply
    token = reply.grant_token
    before = status(vehicle)
    e = echo.fields
    put_cmd(vehicle, header=header("py-rct"), grant_token=token ^ 1, seq=1, steering_rad=0.1, **e())
    put_cmd(vehicle, header=header("intruder"), grant_token=token, seq=2, steering_rad=0.1, **e())
    put_cmd(vehicle, header=header("py-rct"), grant_token=token, seq=3, steering_rad=0.1, **e())  # valid
    time.sleep(0.05)
    put_cmd(vehicle, header=header("py-rct"), grant_token=token, seq=3, steering_rad=0.1, **e())  # replay
    put_cmd(vehicle, header=header("py-rct"), grant_token=token, seq=4, steering_rad=5.0, **e())  # out of range
    old = header("py-rct")
    old.stamp_ns -= 2_000_000_000
    put_cmd(vehicle, header=old, grant_token=token, seq=5, steering_rad=0.1, **e())  # too old
    time.sleep(0.3)
    after = status(vehicle)
    for reason in ["bad_token", "not_grant_holder", "stale_sequence", "out_of_range", "too_old"]:
        assert counter(after, reason) - counter(before, reason) == 1, reason
    assert after.diagnostics.commands_applied - before.diagnostics.commands_applied == 1
    # No more commands: the deadman stops the vehicle.
    time.sleep(1.0)
    st = status(vehicle)
    assert st.state.mode == pb.MODE_SAFE_STOP
    echo.sub.undeclare()


def test_a_peer_naming_the_driving_tower_cannot_take_control(vehicle):
    """The hijack of issue 16, as a hostile peer would try it: read the
    holder's id from the state stream, ask for the grant in its name."""
    echo = Echo(vehicle)
    time.sleep(0.3)
    # The last test's grant lapses 3 s after its last command; then a fresh one.
    deadline = time.time() + 8
    reply = None
    while time.time() < deadline:
        reply = grant(vehicle, "py-driver", pb.GrantRequest.ACTION_ACQUIRE, echo)
        if reply.granted:
            break
        time.sleep(0.3)
    assert reply.granted, reply
    token = reply.grant_token
    stop = threading.Event()

    def drive():
        seq = 0
        while not stop.is_set():
            seq += 1
            put_cmd(vehicle, header=header("py-driver"), grant_token=token, seq=seq, accel_mps2=0.3, **echo.fields())
            time.sleep(0.02)

    driver = threading.Thread(target=drive)
    driver.start()
    try:
        time.sleep(0.5)
        holder = echo.state().grant_holder
        assert holder == "py-driver"
        before = status(vehicle)
        hostile = grant(vehicle, holder, pb.GrantRequest.ACTION_ACQUIRE, echo)  # the name, no token
        assert not hostile.granted and hostile.grant_token == 0, hostile
        assert "bad token" in hostile.reason, hostile
        time.sleep(0.5)
        after = status(vehicle)
        assert after.state.mode == pb.MODE_REMOTE and after.state.grant_holder == "py-driver"
        assert after.state.last_cmd_seq > before.state.last_cmd_seq, "the real holder still drives"
        assert counter(after, "bad_token") == counter(before, "bad_token"), "its commands still accepted"
        assert refusal_count(after, "bad_token") == refusal_count(before, "bad_token") + 1
        # The holder itself re-acquires with its token (a reconnect) and gets a new one.
        again = grant(vehicle, "py-driver", pb.GrantRequest.ACTION_ACQUIRE, echo, token=token)
        assert again.granted and again.grant_token != token, again
    finally:
        stop.set()
        driver.join()
        echo.sub.undeclare()


def test_a_command_flood_is_bounded_before_decoding_and_the_loop_keeps_its_deadline(vehicle):
    """10,000 commands per second for 3 s from one client: the rate bound
    drops them before decoding (counted), and the flood costs the vehicle's
    100 Hz loop at most 1 % of its cycles in deadline misses beyond those of
    an equally long quiet spell just before (this shared 2-core machine
    misses a few on its own)."""
    quiet0 = status(vehicle)
    time.sleep(3.0)
    before = status(vehicle)
    quiet_misses = before.diagnostics.deadline_misses - quiet0.diagnostics.deadline_misses
    t0 = time.time()
    sent = 0
    payload = pb.DriveCommand(header=header("flooder"), grant_token=1, seq=1, gear=pb.GEAR_DRIVE).SerializeToString()
    enc = zenoh.Encoding("application/protobuf;tandem.v1.DriveCommand")
    pub = vehicle.declare_publisher(f"tandem/v/{VID}/control/cmd", encoding=enc)
    while True:
        elapsed = time.time() - t0
        if elapsed >= 3.0:
            break
        target = int(elapsed * 10_000)
        while sent < target:
            pub.put(payload)
            sent += 1
    pub.undeclare()
    time.sleep(0.3)
    after = status(vehicle)
    dropped = after.diagnostics.commands_rate_limited - before.diagnostics.commands_rate_limited
    misses = after.diagnostics.deadline_misses - before.diagnostics.deadline_misses
    cycles = (after.t_s - before.t_s) * 100.0
    print(f"flood: {sent} sent in 3 s, {dropped} dropped at the rate bound, "
          f"{misses} deadline misses in {cycles:.0f} cycles (quiet 3 s before: {quiet_misses})")
    assert sent >= 25_000, f"the client managed only {sent} commands in 3 s"
    assert dropped >= 0.9 * sent - 1000, (dropped, sent)
    assert misses - quiet_misses <= 0.01 * cycles, (misses, quiet_misses, cycles)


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
