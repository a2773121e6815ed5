//! Compiles `proto/**/*.proto` with protox (pure Rust, no system `protoc`) and
//! generates the Rust types with prost.
use std::path::PathBuf;

fn main() {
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
