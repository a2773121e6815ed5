"""Cross-check of our DBC codec (vehicle/dbw/src/dbc.rs, on the `can-dbc`
parser) against the Python `cantools` package, an independent DBC parser and
codec.

Our side is the vectors file that the Rust test `vehicle/dbw/tests/dbc_vectors.rs`
writes on every run (`$CARGO_TARGET_DIR/dbc-vectors.json`; `make test` runs
nextest before this). For the Movebox protocol, cantools must encode the same
physical values to the same bytes and decode our bytes back to the values
within half a scale step; for the real Toyota powertrain DBC (all Motorola),
cantools must decode our random frames to the signal values our codec found.
"""
import importlib.metadata
import json
import os
import pathlib
import re

import pytest

try:
    import cantools
except ImportError as e:  # optional: tests/python/run.sh notes a failed install
    pytest.skip(f"python package cantools not importable ({e}); pip install cantools==45.1.0",
                allow_module_level=True)

ROOT = pathlib.Path(__file__).resolve().parents[2]
MOVEBOX_DBC = ROOT / "config" / "dbc" / "movebox.dbc"
REGENERATE = "cargo nextest run --workspace -E 'test(dbc_vectors)'"


def vectors_path():
    candidates = []
    if os.environ.get("TANDEM_DBC_VECTORS_OUT"):
        candidates.append(pathlib.Path(os.environ["TANDEM_DBC_VECTORS_OUT"]))
    if os.environ.get("CARGO_TARGET_DIR"):
        candidates.append(pathlib.Path(os.environ["CARGO_TARGET_DIR"]) / "dbc-vectors.json")
    if os.environ.get("TANDEM_BIN_DIR"):
        candidates.append(pathlib.Path(os.environ["TANDEM_BIN_DIR"]).parent / "dbc-vectors.json")
    candidates.append(ROOT / "target" / "dbc-vectors.json")
    candidates = list(dict.fromkeys(candidates))
    for p in candidates:
        if p.is_file():
            return p
    pytest.skip("no DBC test vectors in " + ", ".join(str(p) for p in candidates)
                + f": they are written by the Rust test vehicle/dbw/tests/dbc_vectors.rs ({REGENERATE})")


@pytest.fixture(scope="module")
def vectors():
    path = vectors_path()
    if path.stat().st_mtime < MOVEBOX_DBC.stat().st_mtime:
        pytest.fail(f"{path} is older than {MOVEBOX_DBC}: regenerate the vectors with {REGENERATE}")
    with open(path) as f:
        doc = json.load(f)
    print(f"vectors: {path}")
    return doc


def half_step(signal):
    return abs(signal.scale) / 2 + 1e-12


def movebox_checksum(frame_id, data):
    """The Movebox checksum, written from its CM_ comment in the DBC."""
    return ((frame_id & 0xFF) + (frame_id >> 8) + len(data) + sum(data[:7])) % 256


def test_movebox_cantools_encodes_and_decodes_like_ours(vectors):
    db = cantools.database.load_file(str(MOVEBOX_DBC))  # strict: overlaps, ranges, frame bounds
    theirs = {m.name for m in db.messages}
    ours = {v["message"] for v in vectors["movebox"]}
    assert ours == theirs, f"only ours: {ours - theirs}, only cantools: {theirs - ours}"
    bad = []
    worst = (0.0, None)
    integrity = 0
    same_bytes = 0
    for v in vectors["movebox"]:
        msg = db.get_message_by_name(v["message"])
        assert msg.frame_id == v["id"]
        ours_bytes = bytes.fromhex(v["bytes_hex"])
        their_bytes = msg.encode(v["values"], scaling=True, strict=True)
        same_bytes += their_bytes == ours_bytes
        if their_bytes != ours_bytes:
            bad.append(f"{v['message']} {v['kind']}: ours {ours_bytes.hex()}, cantools {their_bytes.hex()} "
                       f"for {v['values']}")
        decoded = msg.decode(ours_bytes, decode_choices=False, scaling=True)
        for name, want in v["values"].items():
            signal = msg.get_signal_by_name(name)
            diff = abs(decoded[name] - want)
            if diff / abs(signal.scale) > worst[0]:
                worst = (diff / abs(signal.scale), f"{v['message']}.{name}")
            if diff > half_step(signal):
                bad.append(f"{v['message']}.{name}: encoded {want}, cantools decodes our bytes to {decoded[name]}")
        if v["integrity"]:
            integrity += 1
            checksum = [s for s in msg.signals if s.start == 56 and s.length == 8][0]
            if ours_bytes[7] != movebox_checksum(msg.frame_id, ours_bytes):
                bad.append(f"{v['message']}: checksum byte {ours_bytes[7]:#04x}, "
                           f"recomputed {movebox_checksum(msg.frame_id, ours_bytes):#04x}")
            assert decoded[checksum.name] == ours_bytes[7]
    print(f"cantools {importlib.metadata.version('cantools')} Movebox cross-check: {len(theirs)} messages, "
          f"{len(vectors['movebox'])} vectors ({integrity} with alive counter and checksum recomputed here), "
          f"bytes identical in {same_bytes}; worst decode difference {worst[0]:.3f} scale steps "
          f"({worst[1]}; random inputs are continuous, so up to 0.5 is rounding)")
    assert not bad, f"{len(bad)} mismatches:\n" + "\n".join(bad[:20])


def loadable_toyota_text(text):
    """The Toyota DBC without its messages whose id is neither an 11-bit
    standard id nor flagged extended (bit 31): cantools refuses the whole file
    for them, our codec marks them unsupported (`toyota_skipped`)."""
    bad = {int(i) for i in re.findall(r"^BO_ (\d+) ", text, re.M)
           if int(i) >> 31 == 0 and int(i) > 0x7FF}
    out, in_bad = [], False
    for line in text.splitlines():
        words = line.split()
        if line.startswith("BO_ "):
            in_bad = int(words[1]) in bad
        elif not line.startswith(" SG_"):
            in_bad = False
        if in_bad or any(w.rstrip(";") in map(str, bad) for w in words[1:4]):
            continue
        out.append(line)
    return "\n".join(out), bad


def test_toyota_cantools_decodes_like_ours(vectors):
    if vectors.get("toyota") is None:
        pytest.skip(f"the Toyota DBC was absent when the vectors were written ({vectors.get('toyota_absent')}); "
                    "set TANDEM_SHARED_DATA")
    path = pathlib.Path(vectors["toyota_dbc"])
    if not path.is_file():
        pytest.skip(f"{path} absent now (set TANDEM_SHARED_DATA)")
    text, bad_ids = loadable_toyota_text(path.read_text(encoding="cp1252"))
    db = cantools.database.load_string(text, strict=True)
    skipped = {s["message"] for s in vectors["toyota_skipped"]}
    assert len(skipped) == len(bad_ids), (
        f"our codec skipped {sorted(skipped)}, the invalid ids are {sorted(bad_ids)}")
    ours = {v["message"] for v in vectors["toyota"]}
    theirs = {m.name for m in db.messages}
    assert ours == theirs, f"only ours: {ours - theirs}, only cantools: {theirs - ours}"
    bad = []
    worst = (0.0, None)
    compared = 0
    for v in vectors["toyota"]:
        msg = db.get_message_by_frame_id(v["id"])
        assert msg.name == v["message"]
        decoded = msg.decode(bytes.fromhex(v["bytes_hex"]), decode_choices=False, scaling=True)
        assert set(decoded) == set(v["signals"]), (v["message"], set(decoded) ^ set(v["signals"]))
        for name, ours_value in v["signals"].items():
            theirs_value = decoded[name]
            diff = abs(theirs_value - ours_value)
            tol = max(1e-9 * max(abs(theirs_value), abs(ours_value)), half_step(msg.get_signal_by_name(name)))
            compared += 1
            if diff > worst[0]:
                worst = (diff, f"{v['message']}.{name}")
            if diff > tol:
                bad.append(f"{v['message']}.{name} of {v['bytes_hex']}: ours {ours_value}, cantools {theirs_value}")
    motorola = sum(1 for m in db.messages for s in m.signals if s.byte_order == "big_endian")
    print(f"cantools {importlib.metadata.version('cantools')} Toyota cross-check: {len(theirs)} messages "
          f"({motorola} Motorola signals), {len(vectors['toyota'])} frames, {compared} signal values, "
          f"worst difference {worst[0]:.3g}" + (f" ({worst[1]})" if worst[1] else " (all identical)")
          + f"; {len(skipped)} messages with invalid ids skipped by both")
    assert not bad, f"{len(bad)} mismatches:\n" + "\n".join(bad[:20])
