//! Build script: for the `chip` binary on a Cortex-M target, puts `memory.x` / `device.x` where
//! cortex-m-rt's `link.x` finds them and links the binary with `-Tlink.x`. Host builds: nothing.
use std::{env, fs, path::PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=device.x");
    let chip = env::var_os("CARGO_FEATURE_CHIP").is_some();
    let target = env::var("TARGET").unwrap_or_default();
    if !chip || !target.starts_with("thumb") {
        return;
    }
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    for file in ["memory.x", "device.x"] {
        fs::copy(file, out.join(file)).unwrap_or_else(|e| panic!("copy {file}: {e}"));
    }
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
}
