//! Compiles `proto/push.proto` with protox (pure Rust, no `protoc` needed) and writes the
//! FileDescriptorSet next to the generated code so MCAP files can embed it as schema data.
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto");
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    let fds = protox::compile(["push.proto"], ["proto"])?;
    let fds_bytes = prost::Message::encode_to_vec(&fds);
    std::fs::write(out_dir.join("push_descriptor.bin"), fds_bytes)?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}
