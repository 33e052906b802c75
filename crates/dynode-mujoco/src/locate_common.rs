// Locating the `mujoco` / `dm-control` Python packages: shared (through `include!`) by build.rs
// (which needs MuJoCo's headers) and src/locate.rs (which needs the library and the suite XML).
// Plain std only.

/// The venv that `crates/dynode-mujoco/install-mujoco.sh` creates: `$DYNODE_MUJOCO_VENV`, else
/// `<workspace>/target/mujoco-venv` (the script honours the same variable).
pub fn venv_dir(workspace: &std::path::Path) -> std::path::PathBuf {
    match std::env::var_os("DYNODE_MUJOCO_VENV") {
        Some(p) => std::path::PathBuf::from(p),
        None => workspace.join("target/mujoco-venv"),
    }
}

/// The Python interpreters asked, in order: `$DYNODE_MUJOCO_PYTHON`, `python3` on the PATH, and
/// the python3 of [`venv_dir`].
pub fn python_candidates(workspace: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    if let Some(p) = std::env::var_os("DYNODE_MUJOCO_PYTHON") {
        out.push(std::path::PathBuf::from(p));
    }
    out.push(std::path::PathBuf::from("python3"));
    out.push(venv_dir(workspace).join("bin/python3"));
    out
}

/// The directory of the installed Python package `package`, found without importing it
/// (`importlib.util.find_spec`), asking each of `python_candidates` in turn. Returns the
/// directory and the interpreter that knew it, or the list of interpreters tried.
pub fn python_package_dir(
    workspace: &std::path::Path,
    package: &str,
) -> Result<(std::path::PathBuf, std::path::PathBuf), String> {
    let code = format!(
        "import importlib.util as u; s = u.find_spec('{package}'); \
         print(list(s.submodule_search_locations)[0] if s else '')"
    );
    let mut tried = Vec::new();
    for py in python_candidates(workspace) {
        let out = std::process::Command::new(&py)
            .arg("-c")
            .arg(&code)
            .stderr(std::process::Stdio::null())
            .output();
        tried.push(py.display().to_string());
        if let Ok(out) = out {
            let dir = String::from_utf8_lossy(&out.stdout).trim().to_string();
            if out.status.success() && !dir.is_empty() && std::path::Path::new(&dir).is_dir() {
                return Ok((std::path::PathBuf::from(dir), py));
            }
        }
    }
    Err(tried.join(", "))
}

/// The MuJoCo shared library inside a directory (the `mujoco` package ships
/// `libmujoco.so.<version>`; `.dylib` / `.dll` on other systems).
pub fn library_in_dir(dir: &std::path::Path) -> Option<std::path::PathBuf> {
    let mut found: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            (name.starts_with("libmujoco") && (name.contains(".so") || name.ends_with(".dylib")))
                || name == "mujoco.dll"
        })
        .collect();
    found.sort();
    found.pop()
}
