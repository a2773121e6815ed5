//! Test vectors from our DBC codec for the independent cross-check with the
//! Python `cantools` package (`tests/python/test_can_crosscheck.py`).
//!
//! Every run writes `$CARGO_TARGET_DIR/dbc-vectors.json` (or the file named
//! by `$TANDEM_DBC_VECTORS_OUT`); `make test` runs nextest before the Python
//! tests, so the Python side always reads fresh vectors:
//! - `movebox`: for every message of `config/dbc/movebox.dbc`, every signal
//!   at its minimum, at its maximum and at zero, then random values (fixed
//!   seed) encoded with the alive counter and checksum: `{message, id, kind,
//!   integrity, values, bytes_hex}`, `values` holding every signal;
//! - `toyota`: for every supported message of the real Toyota DBC
//!   (`$TANDEM_SHARED_DATA/dbc/toyota_2017_ref_pt.dbc`, default
//!   `../shared/data` next to the project), 5 random payloads decoded:
//!   `{message, id, bytes_hex, signals}`; `null` with `toyota_absent` when the
//!   file is not there. `toyota_skipped` lists the messages our codec refuses.
//!
//! Here the vectors are also checked against our own decoder.
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Map, Value};
use tandem_dbw::dbc::{Database, MessageDef, SignalDef};
use tandem_dbw::CanFrame;

const SEED: u64 = 0x7A4D_E3C0_DBC0_0001;
const RANDOM_PER_MESSAGE: usize = 5;
const TOYOTA_FRAMES_PER_MESSAGE: usize = 5;

fn hex(f: &CanFrame) -> String {
    f.payload().iter().map(|b| format!("{b:02x}")).collect()
}

fn out_path() -> PathBuf {
    if let Some(p) = std::env::var_os("TANDEM_DBC_VECTORS_OUT") {
        return PathBuf::from(p);
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .or_else(|| {
            // target/<profile>/deps/dbc_vectors-<hash>
            let exe = std::env::current_exe().ok()?;
            Some(exe.parent()?.parent()?.parent()?.to_path_buf())
        })
        .expect("no CARGO_TARGET_DIR and no target dir above the test executable");
    target.join("dbc-vectors.json")
}

fn toyota_path() -> PathBuf {
    let dir = std::env::var_os("TANDEM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    dir.join("dbc/toyota_2017_ref_pt.dbc")
}

/// A random physical value of the signal: integers for unscaled signals
/// (flags, enums, counters), uniform in the DBC range otherwise.
fn random_value(rng: &mut ChaCha8Rng, s: &SignalDef) -> f64 {
    if s.factor == 1.0 && s.offset == 0.0 {
        rng.gen_range(s.min as i64..=s.max as i64) as f64
    } else {
        rng.gen_range(s.min..=s.max)
    }
}

fn check_decodes_to(db: &Database, m: &MessageDef, f: &CanFrame, values: &[(&str, f64)]) {
    let d = db.decode(f).unwrap();
    assert_eq!(d.message, m.name);
    for &(name, want) in values {
        let s = m.signal(name).unwrap();
        let got = d.get(name).unwrap();
        assert!(
            (got - want).abs() <= s.step() / 2.0 + 1e-12,
            "{}.{name}: encoded {want}, decoded {got}",
            m.name
        );
    }
}

/// Picks a signal's value for a fixed vector.
type Pick = fn(&SignalDef) -> f64;

fn movebox_vectors(db: &Database, rng: &mut ChaCha8Rng) -> Vec<Value> {
    let mut out = Vec::new();
    for m in db.messages() {
        let picks: [(&str, Pick); 3] = [("min", |s| s.min), ("max", |s| s.max), ("zero", |_| 0.0)];
        for (kind, pick) in picks {
            let values: Vec<(&str, f64)> = m.signals.iter().map(|s| (s.name.as_str(), pick(s))).collect();
            let f = db.encode(&m.name, &values).unwrap();
            check_decodes_to(db, m, &f, &values);
            out.push(vector(m, kind, false, &values, &f));
        }
        let (alive_sig, checksum_sig) = m.integrity_signals().unwrap();
        let is_integrity = |s: &SignalDef| s.name == alive_sig.name || s.name == checksum_sig.name;
        for _ in 0..RANDOM_PER_MESSAGE {
            let values: Vec<(&str, f64)> = m
                .signals
                .iter()
                .filter(|s| !is_integrity(s))
                .map(|s| (s.name.as_str(), random_value(rng, s)))
                .collect();
            let alive: u8 = rng.gen();
            let f = db.encode_with_integrity(&m.name, &values, alive).unwrap();
            assert_eq!(db.check_integrity(&f).unwrap(), alive % 16);
            check_decodes_to(db, m, &f, &values);
            // cantools encodes every signal: add the counter and checksum as
            // our codec set them.
            let d = db.decode(&f).unwrap();
            let mut all = values.clone();
            for s in m.signals.iter().filter(|s| is_integrity(s)) {
                all.push((s.name.as_str(), d.get(&s.name).unwrap()));
            }
            out.push(vector(m, "random", true, &all, &f));
        }
    }
    out
}

fn vector(m: &MessageDef, kind: &str, integrity: bool, values: &[(&str, f64)], f: &CanFrame) -> Value {
    let values: Map<String, Value> = values.iter().map(|&(n, v)| (n.to_string(), json!(v))).collect();
    json!({
        "message": m.name,
        "id": m.id,
        "kind": kind,
        "integrity": integrity,
        "values": values,
        "bytes_hex": hex(f),
    })
}

fn toyota_vectors(db: &Database, rng: &mut ChaCha8Rng) -> (Vec<Value>, Vec<Value>) {
    let mut vectors = Vec::new();
    let mut skipped = Vec::new();
    for m in db.messages() {
        if let Some(reason) = &m.unsupported {
            skipped.push(json!({"message": m.name, "reason": reason.to_string()}));
            continue;
        }
        for _ in 0..TOYOTA_FRAMES_PER_MESSAGE {
            let mut data = [0u8; 8];
            rng.fill(&mut data[..usize::from(m.len)]);
            let f = CanFrame::new(m.id, m.extended, &data[..usize::from(m.len)]).unwrap();
            let d = db.decode(&f).unwrap();
            let signals: Map<String, Value> = d.signals.iter().map(|(n, v)| (n.clone(), json!(v))).collect();
            vectors.push(json!({
                "message": m.name,
                "id": m.id,
                "extended": m.extended,
                "bytes_hex": hex(&f),
                "signals": signals,
            }));
        }
    }
    (vectors, skipped)
}

#[test]
fn dbc_vectors_written_for_the_cantools_crosscheck() {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    let movebox_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dbc/movebox.dbc");
    let movebox_path = movebox_path.canonicalize().unwrap();
    let movebox = Database::load(&movebox_path).unwrap();
    let mb = movebox_vectors(&movebox, &mut rng);
    assert_eq!(mb.len(), movebox.messages().len() * (3 + RANDOM_PER_MESSAGE));

    let toyota = toyota_path();
    let mut doc = json!({
        "seed": SEED,
        "movebox_dbc": movebox_path,
        "movebox": mb,
    });
    if toyota.is_file() {
        let toyota = toyota.canonicalize().unwrap();
        let db = Database::load(&toyota).unwrap();
        let (vectors, skipped) = toyota_vectors(&db, &mut rng);
        assert!(!vectors.is_empty());
        eprintln!(
            "Toyota DBC: {} vectors from {} messages; {} messages skipped",
            vectors.len(),
            vectors.len() / TOYOTA_FRAMES_PER_MESSAGE,
            skipped.len()
        );
        doc["toyota_dbc"] = json!(toyota);
        doc["toyota"] = json!(vectors);
        doc["toyota_skipped"] = json!(skipped);
    } else {
        eprintln!(
            "NOTE: {} absent (set TANDEM_SHARED_DATA): no Toyota vectors",
            toyota.display()
        );
        doc["toyota"] = Value::Null;
        doc["toyota_absent"] = json!(toyota);
    }

    let out = out_path();
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir).unwrap();
    }
    // Write then rename: a reader never sees half a file.
    let tmp = out.with_extension(format!("json.tmp{}", std::process::id()));
    std::fs::write(&tmp, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    std::fs::rename(&tmp, &out).unwrap();
    eprintln!(
        "wrote {} Movebox vectors to {}",
        doc["movebox"].as_array().map_or(0, Vec::len),
        out.display()
    );
}
