//! Compiles `proto/**/*.proto` with protox (pure Rust, no system `protoc`) and
//! generates the Rust types with prost.
use std::path::PathBuf;

/// Reference data tests need; absent data turns those tests into ignored
/// (skipped) ones with the reason, instead of passing silently.
const SHARED_MAP: &str = "../../shared/data/maps/lanelet2_mapping_example.osm";

fn main() {
    println!("cargo::rustc-check-cfg=cfg(shared_data)");
    println!("cargo:rerun-if-changed={SHARED_MAP}");
    if std::path::Path::new(SHARED_MAP).exists() {
        println!("cargo:rustc-cfg=shared_data");
    }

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
