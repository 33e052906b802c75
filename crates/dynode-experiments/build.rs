//! Records the git commit the `dynode` binary is built from, so that a run's provenance and
//! `dynode --version` name the commit that computed it, not only the package version:
//! `DYNODE_VERSION` is `0.1.0+68f0f91ab`, or the package version alone without git or a
//! repository (e.g. a crates.io tarball). Uncommitted changes are
//! not recorded (telling them would mean re-running this script on every source change).

use std::path::Path;
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    (out.status.success() && !text.trim().is_empty()).then(|| text.trim().to_string())
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let manifest = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into());
    let dir = Path::new(&manifest);
    let commit = git(dir, &["rev-parse", "--short=9", "HEAD"]).unwrap_or_default();
    // Re-run when HEAD moves: a commit updates the branch's ref (loose or packed), a checkout
    // HEAD itself.
    for (flag, files) in [
        ("--git-dir", &["HEAD"][..]),
        ("--git-common-dir", &["refs/heads", "packed-refs"][..]),
    ] {
        if let Some(git_dir) = git(dir, &["rev-parse", flag]) {
            let git_dir = dir.join(git_dir);
            for f in files {
                let path = git_dir.join(f);
                if path.exists() {
                    println!("cargo:rerun-if-changed={}", path.display());
                }
            }
        }
    }
    let package = std::env::var("CARGO_PKG_VERSION").unwrap_or_default();
    let version = match commit.as_str() {
        "" => package,
        c => format!("{package}+{c}"),
    };
    println!("cargo:rustc-env=DYNODE_VERSION={version}");
}
