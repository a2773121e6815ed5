//! Compiles `proto/**/*.proto` with protox (pure Rust, no system `protoc`) and
//! generates the Rust types with prost.
use std::path::PathBuf;

/// Reference data the tests use (`../shared/data` next to the project, or
/// `$TANDEM_SHARED_DATA`). Absent data turns those tests into ignored
/// (skipped) ones with the reason, instead of passing silently.
fn shared_data() {
    println!("cargo::rustc-check-cfg=cfg(shared_data)");
    println!("cargo:rerun-if-env-changed=TANDEM_SHARED_DATA");
    let dir = std::env::var_os("TANDEM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../../shared/data"));
    let map = dir.join("maps/lanelet2_mapping_example.osm");
    println!("cargo:rerun-if-changed={}", map.display());
    if let Ok(abs) = map.canonicalize() {
        println!("cargo:rustc-cfg=shared_data");
        println!("cargo:rustc-env=TANDEM_SHARED_MAP={}", abs.display());
    }
}

fn main() {
    shared_data();
    #[cfg(feature = "wire")]
    messages();
}

/// The generated messages belong to the `wire` feature.
#[cfg(feature = "wire")]
fn messages() {
    let proto_dir = PathBuf::from("proto");
    let files = ["proto/tandem/v1/tandem.proto"];
    for f in &files {
        println!("cargo:rerun-if-changed={f}");
    }
    let fds = protox::compile(files, [&proto_dir]).expect("compile .proto schemas");
    prost_build::Config::new()
        .compile_fds(fds)
        .expect("generate Rust types from .proto schemas");
}
