//! Finds the reference scans the tests use (`../shared/data/lidar` next to
//! the project, or `$TANDEM_SHARED_DATA/lidar`). Absent data turns those
//! tests into ignored (skipped) ones with the reason.
use std::path::PathBuf;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(shared_lidar)");
    println!("cargo:rerun-if-env-changed=TANDEM_SHARED_DATA");
    let dir = std::env::var_os("TANDEM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../../../shared/data"))
        .join("lidar");
    let probe = dir.join("kitti_000008.bin");
    println!("cargo:rerun-if-changed={}", probe.display());
    if let (true, Ok(abs)) = (probe.exists(), dir.canonicalize()) {
        println!("cargo:rustc-cfg=shared_lidar");
        println!("cargo:rustc-env=TANDEM_SHARED_LIDAR={}", abs.display());
    }
}
