//! Compiles `proto/skillctl.proto` with protox (a Rust protobuf compiler), so no system `protoc`
//! is needed, and also writes the file descriptor set, which the recorder embeds as the MCAP
//! schema.
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let schema = "proto/skillctl.proto";
    println!("cargo:rerun-if-changed={schema}");
    let fds = protox::compile([schema], ["proto"])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("skillctl_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}
