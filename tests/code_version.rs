//! `CODE_VERSION` hashes the code that computes results and nothing else: the built constant
//! matches the build script's hash of `src/`, and an edit to the server, the command line or
//! `main.rs` leaves it alone while an edit to the campaign code moves it.

use std::path::{Path, PathBuf};

#[allow(dead_code)]
#[path = "../build.rs"]
mod build_script;

fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        let q = to.join(e.file_name());
        if p.is_dir() {
            copy_tree(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

fn append(p: &Path, text: &str) {
    let mut s = std::fs::read_to_string(p).unwrap_or_default();
    s.push_str(text);
    std::fs::write(p, s).unwrap();
}

#[test]
fn code_version_covers_the_computing_code_only() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let h = build_script::hash_sources(&src);
    assert_eq!(
        mlc::campaign::CODE_VERSION,
        format!("{}-{h:016x}", env!("CARGO_PKG_VERSION")),
        "the built CODE_VERSION is not the hash of src/ (built from other sources?)"
    );

    let tmp: PathBuf =
        std::env::temp_dir().join(format!("mlc-code-version-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    copy_tree(&src, &tmp);
    assert_eq!(build_script::hash_sources(&tmp), h);
    // Presentation code: a handler, a CLI command, the binary's entry point.
    std::fs::create_dir_all(tmp.join("web")).unwrap();
    append(&tmp.join("web/handler.rs"), "// a new route\n");
    append(&tmp.join("cmd/campaign.rs"), "// another flag\n");
    append(&tmp.join("main.rs"), "// another subcommand\n");
    assert_eq!(
        build_script::hash_sources(&tmp),
        h,
        "presentation code moved the version"
    );
    // Code that computes results.
    append(&tmp.join("campaign/run.rs"), "// a change to the loop\n");
    let moved = build_script::hash_sources(&tmp);
    assert_ne!(moved, h);
    // A new file in a computing module counts too.
    append(&tmp.join("gp/new_op.rs"), "// an operator\n");
    assert_ne!(build_script::hash_sources(&tmp), moved);
    std::fs::remove_dir_all(&tmp).unwrap();
}
