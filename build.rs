//! Build-time facts: `MLC_CODE_VERSION`, a hash of the code that computes results — every file
//! under `src/` (paths and contents, in sorted order) except those that only present results:
//! the server (`src/web/`) and the command line (`src/cmd/`, `src/main.rs`). Stored campaigns
//! record which code produced them without needing git, and an edit to a handler or a CLI flag
//! does not mark every stored campaign as computed by other code. `tests/code_version.rs`
//! includes this file to check the hash against the built constant.

use std::path::{Path, PathBuf};

/// Paths under `src/` that present results but never compute them.
pub const PRESENTATION: [&str; 3] = ["web", "cmd", "main.rs"];

fn files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if PRESENTATION.iter().any(|x| p == root.join(x)) {
            continue;
        }
        if p.is_dir() {
            files(root, &p, out);
        } else {
            out.push(p);
        }
    }
}

/// FNV-1a 64 over the relative path and contents of every hashed file under `root`, in sorted
/// order: stable across toolchains, enough to tell two source trees apart.
pub fn hash_sources(root: &Path) -> u64 {
    let mut all = Vec::new();
    files(root, root, &mut all);
    all.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut feed = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for p in &all {
        let rel = p.strip_prefix(root).unwrap_or(p);
        feed(rel.to_string_lossy().as_bytes());
        feed(&std::fs::read(p).unwrap_or_default());
    }
    h
}

#[allow(dead_code)] // the tests include this file for `hash_sources` alone
fn main() {
    // Any change under src/ reruns this (it is cheap); only the hashed files move the version.
    println!("cargo:rerun-if-changed=src");
    let h = hash_sources(Path::new("src"));
    println!(
        "cargo:rustc-env=MLC_CODE_VERSION={}-{h:016x}",
        std::env::var("CARGO_PKG_VERSION").unwrap_or_default()
    );
}
