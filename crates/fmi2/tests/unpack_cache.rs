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
    let stale = cache.path().join(".tmp-999999999-abcDEF");
    std::fs::create_dir_all(stale.join("binaries")).unwrap();
    let report = clean(cache.path()).unwrap();
    assert_eq!(report.in_use, vec![kept.unpacked_dir().to_path_buf()]);
    assert_eq!(report.removed.len(), 2, "{report:?}");
    assert!(report.bytes > 0);
    assert!(report.foreign.is_empty(), "{report:?}");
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
fn identical_duplicate_entries_are_accepted_and_conflicting_ones_refused() {
    let dir = tempfile::tempdir().unwrap();
    // The same name, size, CRC and bytes (as some build tools write):
    // accepted everywhere, and said once by the archive's warnings.
    let path = archive_with_duplicate(dir.path(), "resources/data.txt", b"first");
    for options in [OpenOptions::default(), cached(dir.path())] {
        // Opened as far as the missing library: the archive was accepted.
        let err = Fmu::open_with(&path, &options).unwrap_err();
        assert!(
            matches!(err, Fmi2Error::NoBinaryForPlatform { .. }),
            "{err}"
        );
    }
    let archive = fmi2::FmuArchive::read(&path).unwrap();
    let warnings: Vec<String> = archive.warnings().iter().map(|p| p.to_string()).collect();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("resources/data.txt"), "{warnings:?}");
    assert!(fmi2::validate_fmu(&path)
        .unwrap()
        .iter()
        .any(|p| p.message.contains("resources/data.txt") && p.message.contains("more than once")));
    // Other bytes under the same name: which copy would be used is
    // arbitrary, so it is refused.
    let path = archive_with_duplicate(dir.path(), "resources/data.txt", b"other");
    for options in [OpenOptions::default(), cached(dir.path())] {
        let err = Fmu::open_with(&path, &options).unwrap_err();
        assert!(err.to_string().contains("duplicate entry name"), "{err}");
        assert!(err.to_string().contains("resources/data.txt"), "{err}");
    }
    let err = fmi2::FmuArchive::read(&path).unwrap_err();
    assert!(err.to_string().contains("the copies differ"), "{err}");
}

/// The cached copy of the fixture's library.
fn cached_library(fmu: &Fmu) -> std::path::PathBuf {
    fmu.unpacked_dir().join("binaries/linux64/first_order.so")
}

/// Opens through the cache and runs one step: the library is usable.
fn open_and_step(path: &Path, cache: &Path) -> Fmu {
    let fmu = Fmu::open_with(path, &cached(cache)).unwrap();
    let mut inst = fmu.instantiate("x", false, false).unwrap();
    inst.setup_experiment(None, 0.0, None).unwrap();
    inst.enter_initialization_mode().unwrap();
    inst.exit_initialization_mode().unwrap();
    inst.do_step(0.0, 0.1).unwrap();
    drop(inst);
    fmu
}

#[test]
fn a_damaged_cache_entry_is_unpacked_again_before_use() {
    let fmu = fixture_fmu(Variant::FirstOrder, &Md::default());
    let cache = tempfile::tempdir().unwrap();
    let first = open_and_step(&fmu.path, cache.path());
    let library = cached_library(&first);
    let original = std::fs::read(&library).unwrap();
    let md = first.unpacked_dir().join("modelDescription.xml");
    assert!(first.unpacked_dir().join(unpack_cache::MANIFEST).is_file());
    drop(first);
    // Truncated (SIGBUS on load without the check), replaced by other
    // bytes of the same size, the model description deleted, the
    // manifest deleted (an entry of a tclrl before manifests).
    type Damage<'a> = Box<dyn Fn() + 'a>;
    let damages: [(&str, Damage); 4] = [
        (
            "truncated",
            Box::new(|| std::fs::write(&library, &original[..original.len() / 2]).unwrap()),
        ),
        (
            "replaced",
            Box::new(|| {
                let mut other = original.clone();
                let mid = other.len() / 2;
                other[mid] ^= 0xff;
                std::fs::write(&library, other).unwrap()
            }),
        ),
        ("deleted", Box::new(|| std::fs::remove_file(&md).unwrap())),
        (
            "no manifest",
            Box::new(|| {
                let dir = library
                    .parent()
                    .unwrap()
                    .parent()
                    .unwrap()
                    .parent()
                    .unwrap();
                std::fs::remove_file(dir.join(unpack_cache::MANIFEST)).unwrap()
            }),
        ),
    ];
    for (what, damage) in &damages {
        damage();
        let again = open_and_step(&fmu.path, cache.path());
        assert_eq!(std::fs::read(&library).unwrap(), original, "{what}");
        assert!(md.is_file(), "{what}");
        assert!(again.unpacked_dir().join(unpack_cache::MANIFEST).is_file());
        drop(again);
        // Nothing left beside the entry and its lock.
        let sha = unpack_cache::sha256_file(&fmu.path).unwrap();
        assert_eq!(
            entries(cache.path()),
            vec![sha.clone(), format!("{sha}.lock")],
            "{what}"
        );
    }
}

#[test]
fn concurrent_opens_of_a_damaged_entry_all_get_a_verified_copy() {
    let fmu = fixture_fmu(Variant::FirstOrder, &Md::default());
    let cache = tempfile::tempdir().unwrap();
    let library = cached_library(&open_and_step(&fmu.path, cache.path()));
    std::fs::write(&library, b"not a library").unwrap();
    std::thread::scope(|s| {
        for _ in 0..4 {
            s.spawn(|| drop(open_and_step(&fmu.path, cache.path())));
        }
    });
    let sha = unpack_cache::sha256_file(&fmu.path).unwrap();
    assert_eq!(
        entries(cache.path()),
        vec![sha.clone(), format!("{sha}.lock")]
    );
}

#[test]
fn an_archive_with_an_entry_named_like_the_manifest_is_refused_by_the_cache() {
    let fmu = fmu_with(&[
        Entry::File("modelDescription.xml", Md::default().xml().into_bytes()),
        Entry::File(
            unpack_cache::MANIFEST,
            b"tclrl unpack manifest 1\n".to_vec(),
        ),
    ]);
    let cache = tempfile::tempdir().unwrap();
    let err = Fmu::open_with(&fmu.path, &cached(cache.path())).unwrap_err();
    assert!(err.to_string().contains("reserved"), "{err}");
    assert!(err.to_string().contains(unpack_cache::MANIFEST), "{err}");
}

#[test]
fn clean_removes_only_the_caches_own_entries() {
    let fmu = fixture_fmu(Variant::FirstOrder, &Md::default());
    let cache = tempfile::tempdir().unwrap();
    let root = cache.path();
    drop(open_and_step(&fmu.path, root));
    let sha = unpack_cache::sha256_file(&fmu.path).unwrap();
    // What a user may have where the cache is (TCLRL_CACHE_DIR=.): a
    // directory, files, a 64-hex directory that is not an entry, a
    // temporary-looking name of the wrong shape, a link to a directory
    // named like an entry.
    let outside = tempfile::tempdir().unwrap();
    std::fs::write(outside.path().join("precious"), b"keep").unwrap();
    let hex64 = "ab".repeat(32);
    let linked = "cd".repeat(32);
    std::fs::create_dir_all(root.join("mydata/sub")).unwrap();
    std::fs::write(root.join("mydata/sub/file.txt"), b"keep").unwrap();
    std::fs::write(root.join("notes.txt"), b"keep").unwrap();
    std::fs::create_dir_all(root.join(&hex64)).unwrap();
    std::fs::write(root.join(&hex64).join("file"), b"keep").unwrap();
    std::fs::create_dir_all(root.join(".tmp-999999999-x/keep")).unwrap();
    std::os::unix::fs::symlink(outside.path(), root.join(&linked)).unwrap();
    std::fs::write(root.join(format!("{linked}.lock")), b"").unwrap();
    let report = clean(root).unwrap();
    assert_eq!(report.removed, vec![root.join(&sha)]);
    let mut foreign = report.foreign.clone();
    foreign.sort();
    let mut expected = vec![
        root.join(".tmp-999999999-x"),
        root.join(&hex64),
        root.join(&linked),
        root.join("mydata"),
        root.join("notes.txt"),
    ];
    expected.sort();
    assert_eq!(foreign, expected);
    assert!(root.join("mydata/sub/file.txt").is_file());
    assert!(root.join(&hex64).join("file").is_file());
    assert!(root.join(".tmp-999999999-x/keep").is_dir());
    assert!(outside.path().join("precious").is_file());
    assert!(
        !root.join(format!("{hex64}.lock")).exists(),
        "no lock file made for a foreign directory"
    );
}
