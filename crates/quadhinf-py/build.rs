//! Builds the FMU library (`fmu/`, crate `quadfmu`) and embeds it in `_core`, so a wheel carries a working FMU
//! binary and users need no Rust toolchain to export FMUs.
//!
//! The nested `cargo build` uses its own target directory (next to the outer profile directories, shared by every
//! outer profile, so `cargo clippy`, `cargo test` and `maturin build` build quadfmu once between them) to avoid
//! waiting on the outer build's lock. It joins the outer jobserver through CARGO_MAKEFLAGS, so it does not
//! oversubscribe the machine.
//!
//! The nested cargo inherits the outer build's environment, so under `maturin build --zig --compatibility
//! manylinux_2_28` it links with maturin's zig linker too: the FMU library gets the wheel's glibc 2.28 baseline
//! (`.ci/check_dist.py` checks both). maturin then names the target explicitly, which puts the nested build under
//! `target/<triple>/quadfmu-nested`, apart from the host-linked one of `cargo test`.

use std::env;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn main() {
    let manifest_dir = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    let root = manifest_dir
        .join("../..")
        .canonicalize()
        .expect("workspace root");
    let out_dir = PathBuf::from(env::var("OUT_DIR").expect("OUT_DIR"));
    for p in [
        "fmu/src",
        "fmu/Cargo.toml",
        "fmu/build.rs",
        "crates/quadcore",
        "Cargo.toml",
        "Cargo.lock",
    ] {
        println!("cargo:rerun-if-changed={}", root.join(p).display());
    }

    // OUT_DIR is <target>[/<triple>]/<profile>/build/<pkg>-<hash>/out.
    let nested = out_dir
        .ancestors()
        .nth(4)
        .unwrap_or(&out_dir)
        .join("quadfmu-nested");
    let target = env::var("TARGET").expect("TARGET");
    let host = env::var("HOST").expect("HOST");
    let cargo = env::var("CARGO").unwrap_or_else(|_| "cargo".into());

    let mut cmd = Command::new(cargo);
    cmd.current_dir(&root)
        .args([
            "build",
            "--release",
            "-p",
            "quadfmu",
            "--lib",
            "--target-dir",
        ])
        .arg(&nested)
        .args(["--config", "profile.release.strip=\"symbols\""])
        // Cargo reads build-script stdout for directives: keep the nested build's off it.
        .stdout(Stdio::null())
        // Outer `cargo clippy` wraps rustc in clippy-driver; the FMU only needs compiling.
        .env_remove("RUSTC_WORKSPACE_WRAPPER")
        .env_remove("CLIPPY_ARGS");
    if target != host {
        cmd.args(["--target", &target]);
    }
    let status = cmd
        .status()
        .expect("could not run cargo for the FMU library");
    assert!(
        status.success(),
        "building the FMU library (cargo build -p quadfmu) failed: {status}"
    );

    let profile_dir = if target != host {
        nested.join(&target)
    } else {
        nested.clone()
    }
    .join("release");
    let lib = profile_dir.join(library_name(
        &env::var("CARGO_CFG_TARGET_OS").unwrap_or_default(),
    ));
    copy(&lib, &out_dir.join("quadfmu-binary"));
}

fn library_name(os: &str) -> &'static str {
    match os {
        "windows" => "quadfmu.dll",
        "macos" => "libquadfmu.dylib",
        _ => "libquadfmu.so",
    }
}

fn copy(from: &Path, to: &Path) {
    std::fs::copy(from, to)
        .unwrap_or_else(|e| panic!("cannot copy {} to {}: {e}", from.display(), to.display()));
}
