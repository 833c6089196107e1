//! Compiles proto/plpp.proto with the protoc shipped in the protoc-bin-vendored
//! crate, so a clean clone builds with nothing installed and nothing downloaded.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protoc = protoc_bin_vendored::protoc_bin_path()?;
    std::env::set_var("PROTOC", protoc);
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    println!("cargo:rerun-if-changed=proto/plpp.proto");
    tonic_prost_build::configure()
        .file_descriptor_set_path(out.join("plpp_descriptor.bin"))
        .compile_protos(&["proto/plpp.proto"], &["proto"])?;
    Ok(())
}
