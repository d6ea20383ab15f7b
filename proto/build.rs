//! Compiles `explorer/v1/explorer.proto` into Rust (messages, client and server) and writes the
//! file descriptor set that server reflection serves. The `protoc` used is the one vendored by
//! `protoc-bin-vendored`, so no system installation is needed.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protoc = protoc_bin_vendored::protoc_bin_path()?;
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    let mut config = tonic_prost_build::Config::new();
    config.protoc_executable(protoc);
    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        // No `connect` helper: it needs tonic's transport, which a client brings itself.
        .build_transport(false)
        // prost's codec, with undecodable messages as INVALID_ARGUMENT (src/codec.rs).
        .codec_path("crate::codec::ExplorerCodec")
        .file_descriptor_set_path(out_dir.join("explorer_v1_descriptor.bin"))
        .compile_with_config(config, &["explorer/v1/explorer.proto"], &["."])?;
    Ok(())
}
