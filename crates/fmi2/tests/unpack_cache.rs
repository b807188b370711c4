//! The unpack cache (`OpenOptions::unpack_cache`): one extraction per
//! archive content, shared by opens and instances, kept while in use and
//! removed by `clean` otherwise; and what is never an FMU (a FIFO, an
//! archive with two entries of one name).

mod common;

use std::path::Path;
use std::process::Command;

use common::{fixture_fmu, fmu_with, Entry, Md, Variant};
use fmi2::unpack_cache::{self, clean};
use fmi2::{Fmi2Error, Fmu, OpenOptions};

fn cached(root: &Path) -> OpenOptions {
    OpenOptions {
        unpack_cache: Some(root.to_path_buf()),
        ..OpenOptions::default()
    }
}

fn entries(root: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn an_fmu_is_unpacked_once_by_its_sha256_and_shared_by_every_open() {
    let fmu = fixture_fmu(Variant::FirstOrder, &Md::default());
    let cache = tempfile::tempdir().unwrap();
    let sha = unpack_cache::sha256_file(&fmu.path).unwrap();
    let a = Fmu::open_with(&fmu.path, &cached(cache.path())).unwrap();
    assert_eq!(a.unpacked_dir(), cache.path().join(&sha));
    let library = a.unpacked_dir().join("binaries/linux64/first_order.so");
    let first = std::fs::metadata(&library).unwrap().modified().unwrap();
    // A copy of the same bytes elsewhere is the same entry, not unpacked again.
    let copy = fmu.dir.path().join("copy.fmu");
    std::fs::copy(&fmu.path, &copy).unwrap();
    let b = Fmu::open_with(&copy, &cached(cache.path())).unwrap();
    assert_eq!(b.unpacked_dir(), a.unpacked_dir());
    assert_eq!(
        std::fs::metadata(&library).unwrap().modified().unwrap(),
        first
    );
    let mut inst = b.instantiate("x", false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    // Dropping everything keeps the entry for the next run.
    drop((inst, a, b));
    assert!(cache.path().join(&sha).is_dir());
    assert_eq!(
        entries(cache.path()),
        vec![sha.clone(), format!("{sha}.lock")]
    );
}

#[test]
fn clean_removes_what_no_process_uses_and_keeps_the_rest() {
    let one = fixture_fmu(Variant::FirstOrder, &Md::default());
    let other = fixture_fmu(
        Variant::FirstOrder,
        &Md {
            guid: "{another-fixture}",
            ..Md::default()
        },
    );
    let cache = tempfile::tempdir().unwrap();
    let kept = Fmu::open_with(&one.path, &cached(cache.path())).unwrap();
    drop(Fmu::open_with(&other.path, &cached(cache.path())).unwrap());
    // A partial unpack of a process that is gone.
    let stale = cache.path().join(".tmp-999999999-abc");
    std::fs::create_dir_all(stale.join("binaries")).unwrap();
    let report = clean(cache.path()).unwrap();
    assert_eq!(report.in_use, vec![kept.unpacked_dir().to_path_buf()]);
    assert_eq!(report.removed.len(), 2, "{report:?}");
    assert!(report.bytes > 0);
    assert!(!stale.exists());
    assert!(kept.unpacked_dir().is_dir());
    drop(kept);
    let report = clean(cache.path()).unwrap();
    assert_eq!(report.removed.len(), 1);
    assert!(report.in_use.is_empty());
    // Cleaning a cache that does not exist is fine.
    assert_eq!(
        clean(&cache.path().join("none")).unwrap(),
        Default::default()
    );
}

#[test]
fn a_failed_unpack_leaves_nothing_in_the_cache() {
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", Md::default().xml().into_bytes()),
        Entry::File("../escape.txt", b"x".to_vec()),
    ]);
    let cache = tempfile::tempdir().unwrap();
    let err = Fmu::open_with(&fmu.path, &cached(cache.path())).unwrap_err();
    assert!(matches!(err, Fmi2Error::ParentDirEntry { .. }), "{err:?}");
    let left: Vec<String> = entries(cache.path())
        .into_iter()
        .filter(|n| !n.ends_with(".lock"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

fn mkfifo(path: &Path) {
    let ok = Command::new("mkfifo").arg(path).status().unwrap().success();
    assert!(ok, "mkfifo {}", path.display());
}

#[test]
fn a_fifo_given_as_the_fmu_is_refused_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("model.fmu");
    mkfifo(&fifo);
    for options in [OpenOptions::default(), cached(dir.path())] {
        let err = Fmu::open_with(&fifo, &options).unwrap_err();
        assert!(matches!(err, Fmi2Error::NotAZip { .. }), "{err:?}");
        assert!(err.to_string().contains("FIFO"), "{err}");
    }
    let err = fmi2::FmuArchive::read(&fifo).unwrap_err();
    assert!(err.to_string().contains("FIFO"), "{err}");
    // A symbolic link to the FIFO is the FIFO.
    let link = dir.path().join("link.fmu");
    std::os::unix::fs::symlink(&fifo, &link).unwrap();
    assert!(Fmu::open(&link).unwrap_err().to_string().contains("FIFO"));
}

/// An archive with two entries named `name`: written under two names of
/// the same length, then the second renamed in the raw bytes (local header
/// and central directory), which keeps the archive valid.
fn archive_with_duplicate(dir: &Path, name: &str, second: &[u8]) -> std::path::PathBuf {
    let stand_in: String = name
        .chars()
        .map(|c| if c == '/' || c == '.' { c } else { 'Z' })
        .collect();
    assert_ne!(stand_in, name);
    let path = dir.join("dup.fmu");
    common::write_zip(
        &path,
        &[
            Entry::File("modelDescription.xml", Md::default().xml().into_bytes()),
            Entry::File(name, b"first".to_vec()),
            Entry::File(&stand_in, second.to_vec()),
        ],
    );
    let bytes = std::fs::read(&path).unwrap();
    let (from, to) = (stand_in.as_bytes(), name.as_bytes());
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    let mut replaced = 0;
    while i < bytes.len() {
        if bytes[i..].starts_with(from) {
            out.extend_from_slice(to);
            i += from.len();
            replaced += 1;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    assert_eq!(replaced, 2, "local header and central directory");
    std::fs::write(&path, out).unwrap();
    path
}

#[test]
fn exact_duplicate_entries_are_refused_whatever_their_contents() {
    let dir = tempfile::tempdir().unwrap();
    for second in [&b"first"[..], &b"other"[..]] {
        let path = archive_with_duplicate(dir.path(), "resources/data.txt", second);
        for options in [OpenOptions::default(), cached(dir.path())] {
            let err = Fmu::open_with(&path, &options).unwrap_err();
            assert!(err.to_string().contains("duplicate entry name"), "{err}");
            assert!(err.to_string().contains("resources/data.txt"), "{err}");
        }
        let err = fmi2::FmuArchive::read(&path).unwrap_err();
        assert!(err.to_string().contains("duplicate entry name"), "{err}");
    }
}
