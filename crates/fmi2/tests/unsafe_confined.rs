//! The lints forbid `unsafe` in every other crate; inside fmi2 the crate
//! denies it and `lib.rs` allows it on `mod ffi` only. A deny can be lifted
//! by another `#[allow]`, so this test closes that gap: no other file of
//! the crate may lift it or contain `unsafe`.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn unsafe_code_is_allowed_only_on_the_ffi_module() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["src", "tests", "benches"] {
        rust_files(&root.join(dir), &mut files);
    }
    assert!(files.len() > 5, "{files:?}");
    let this_file = root.join("tests/unsafe_confined.rs");
    for file in files {
        if file == this_file {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        let relative = file
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let allows = text.matches("allow(unsafe_code)").count();
        match relative.as_str() {
            "src/lib.rs" => {
                assert_eq!(allows, 1, "src/lib.rs allows unsafe code once, on mod ffi");
                assert!(text.contains("#[allow(unsafe_code)]\nmod ffi;"));
            }
            ffi if ffi.starts_with("src/ffi/") => assert_eq!(allows, 0),
            other => {
                assert_eq!(allows, 0, "{other} lifts the unsafe_code lint");
                let code_lines = text
                    .lines()
                    .filter(|l| !l.trim_start().starts_with("//"))
                    .filter(|l| l.contains("unsafe ") || l.contains("unsafe{"));
                assert_eq!(code_lines.count(), 0, "{other} contains unsafe code");
            }
        }
    }
}
