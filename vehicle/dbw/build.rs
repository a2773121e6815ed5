//! Facts the tests depend on, found at build time so that tests needing
//! something absent are reported as ignored (skipped) with the reason,
//! instead of passing silently:
//! - `shared_data`: the Toyota reference DBC in `../shared/data` (or
//!   `$TANDEM_SHARED_DATA`), its path in `TANDEM_SHARED_DBC`;
//! - `has_vcan`: a SocketCAN `vcan0` interface on the build machine.
use std::path::PathBuf;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(shared_data)");
    println!("cargo::rustc-check-cfg=cfg(has_vcan)");
    println!("cargo:rerun-if-env-changed=TANDEM_SHARED_DATA");
    let dir = std::env::var_os("TANDEM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../../../shared/data"));
    let dbc = dir.join("dbc/toyota_2017_ref_pt.dbc");
    println!("cargo:rerun-if-changed={}", dbc.display());
    if let Ok(abs) = dbc.canonicalize() {
        println!("cargo:rustc-cfg=shared_data");
        println!("cargo:rustc-env=TANDEM_SHARED_DBC={}", abs.display());
    }
    if std::path::Path::new("/sys/class/net/vcan0").exists() {
        println!("cargo:rustc-cfg=has_vcan");
    }
}
