//! The exporter's build identity: a SHA-256 of everything that decides
//! what an export writes (the sources of `modelica-fmu` and `fmu-codegen`,
//! the C runtime embedded in every FMU, the workspace's version and the
//! pinned rumoca front end from `Cargo.lock`), so a changed exporter gets a new export key and
//! every cached or checked-out export is made again. The binary's size or
//! mtime would change on every rebuild and `generationTool`'s version
//! never does.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            files(&p, out);
        } else {
            out.push(p);
        }
    }
}

fn main() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut h = Sha256::new();
    for name in ["modelica-fmu", "fmu-codegen"] {
        let dir = crates.join(name);
        let mut all = vec![dir.join("Cargo.toml")];
        for sub in ["src", "c"] {
            // Only paths that exist: cargo takes a missing one as changed
            // and would run this script (and rebuild env-model) every time.
            if dir.join(sub).is_dir() {
                println!("cargo:rerun-if-changed={}", dir.join(sub).display());
                files(&dir.join(sub), &mut all);
            }
        }
        println!(
            "cargo:rerun-if-changed={}",
            dir.join("Cargo.toml").display()
        );
        all.sort();
        for p in all {
            let Ok(bytes) = std::fs::read(&p) else {
                continue;
            };
            let rel = p.strip_prefix(&crates).unwrap_or(&p).to_string_lossy();
            h.update((rel.len() as u64).to_le_bytes());
            h.update(rel.as_bytes());
            h.update((bytes.len() as u64).to_le_bytes());
            h.update(&bytes);
        }
    }
    // The workspace's version, which `generationTool` writes into every
    // model description.
    let manifest = crates.join("../Cargo.toml");
    println!("cargo:rerun-if-changed={}", manifest.display());
    if let Ok(text) = std::fs::read_to_string(&manifest) {
        if let Some(package) = text.split("[workspace.package]").nth(1) {
            h.update(package.split("\n[").next().unwrap_or("").trim().as_bytes());
        }
    }
    // The front end's exact version, as locked (`name = "rumoca"` and the
    // lines after it up to the next package).
    let lock = crates.join("../Cargo.lock");
    println!("cargo:rerun-if-changed={}", lock.display());
    if let Ok(text) = std::fs::read_to_string(&lock) {
        for package in text.split("[[package]]") {
            if package.trim_start().starts_with("name = \"rumoca") {
                h.update(package.trim().as_bytes());
            }
        }
    }
    let id: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=TCLRL_EXPORTER_IDENTITY={id}");
}
