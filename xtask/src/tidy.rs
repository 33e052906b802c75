//! `cargo xtask tidy`: every Rust source file starts with a `//!` doc comment saying what it is for.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};

pub fn run(root: &Path) -> Result<()> {
    let mut files = Vec::new();
    for dir in ["crates", "xtask", "tests"] {
        collect_rs(&root.join(dir), &mut files)?;
    }
    // Fragments pulled in with `include!("...")` are not modules: they cannot hold `//!`.
    let mut included = Vec::new();
    for file in &files {
        let text = fs::read_to_string(file)?;
        for (i, _) in text.match_indices("include!(\"") {
            let rest = &text[i + "include!(\"".len()..];
            if let Some(end) = rest.find('"') {
                let dir = file.parent().unwrap_or(root);
                included.push(dir.join(&rest[..end]));
            }
        }
    }
    let mut bad = Vec::new();
    for file in &files {
        if included.iter().any(|inc| same_file(inc, file)) {
            continue;
        }
        let text = fs::read_to_string(file)?;
        if !starts_with_module_doc(&text) {
            bad.push(
                file.strip_prefix(root)
                    .unwrap_or(file)
                    .display()
                    .to_string(),
            );
        }
    }
    if bad.is_empty() {
        println!("tidy: {} .rs files, all start with a //! doc", files.len());
        Ok(())
    } else {
        for b in &bad {
            eprintln!("tidy: {b} does not start with a `//!` doc comment");
        }
        bail!("{} file(s) without a module doc", bad.len())
    }
}

fn collect_rs(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    for entry in fs::read_dir(dir)? {
        let path = entry?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if path.is_dir() {
            if name != "target" && !name.starts_with('.') {
                collect_rs(&path, out)?;
            }
        } else if name.ends_with(".rs") {
            out.push(path);
        }
    }
    out.sort();
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// True when the first non-blank line is a `//!` inner doc comment.
fn starts_with_module_doc(text: &str) -> bool {
    text.lines()
        .find(|l| !l.trim().is_empty())
        .is_some_and(|l| l.trim_start().starts_with("//!"))
}

#[cfg(test)]
mod tests {
    use super::starts_with_module_doc;

    #[test]
    fn module_doc_detection() {
        assert!(starts_with_module_doc("//! doc\nfn main() {}"));
        assert!(starts_with_module_doc("\n\n//! doc"));
        assert!(!starts_with_module_doc("// plain comment\n//! doc"));
        assert!(!starts_with_module_doc("fn main() {}"));
        assert!(!starts_with_module_doc(""));
    }
}
