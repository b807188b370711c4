//! End to end, the hostile pass of FMU archives and caches: the unpack
//! cache verifies what it reuses, cache clean removes only its own entries,
//! model descriptions parse in linear time.

mod common;

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::Output;

use common::fixture_fmu;
use common::hostile::{fails, ok, run, s, stderr};

/// The importer's fixture FMU (first-order lag; not tclrl's, so isolated
/// by default) in `dir`, its model description edited by `edit`.
fn fixture(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    fixture_fmu(dir, "first_order", &[], edit)
}

/// `fmu simulate FMU` for one second into `out`, with `extra` flags.
fn simulate(home: &Path, fmu: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "fmu",
        "simulate",
        s(fmu),
        "--stop",
        "1",
        "--step",
        "0.1",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    run(home, &args, &[])
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The unpack cache's entries (directories named by a SHA-256).
fn cache_entries(home: &Path) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(home.join("cache/unpacked"))
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_dir() && p.file_name().is_some_and(|n| n.len() == 64))
                .collect()
        })
        .unwrap_or_default();
    dirs.sort();
    dirs
}

/// Lines of `text` containing `needle`.
fn lines_with<'t>(text: &'t str, needle: &str) -> Vec<&'t str> {
    text.lines().filter(|l| l.contains(needle)).collect()
}

// -- the unpack cache verifies what it reuses ---------------------------------

#[test]
fn a_damaged_cache_entry_is_reported_in_one_line_and_unpacked_again() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = fixture(h, |x| x);
    let reference = h.join("reference.csv");
    let first = simulate(h, &fmu, &reference, &[]);
    assert!(first.status.success(), "{}", stderr(&first));
    let entries = cache_entries(h);
    assert_eq!(entries.len(), 1, "{entries:?}");
    let entry = &entries[0];
    let library = entry.join("binaries/linux64/first_order.so");
    let original = std::fs::read(&library).unwrap();
    // Each damage, isolated (the FMU's default) and in process.
    type Damage<'a> = Box<dyn Fn() + 'a>;
    let damages: Vec<(&str, Damage)> = vec![
        (
            "binaries/linux64/first_order.so",
            Box::new(|| std::fs::write(&library, &original[..original.len() / 3]).unwrap()),
        ),
        (
            "binaries/linux64/first_order.so",
            Box::new(|| {
                let mut other = original.clone();
                let end = other.len() - 1;
                other[end] ^= 0x5a;
                std::fs::write(&library, other).unwrap()
            }),
        ),
        (
            "modelDescription.xml",
            Box::new(|| std::fs::remove_file(entry.join("modelDescription.xml")).unwrap()),
        ),
    ];
    for (mode, flags) in [("isolated", &[][..]), ("in process", &["--in-process"][..])] {
        for (file, damage) in &damages {
            damage();
            let out = h.join("out.csv");
            let again = simulate(h, &fmu, &out, flags);
            let err = stderr(&again);
            assert!(again.status.success(), "{mode}, {file}: {err}");
            let warned = lines_with(&err, "is damaged");
            assert_eq!(warned.len(), 1, "{mode}, {file}: {err}");
            assert!(
                warned[0].contains(file) && warned[0].contains("again"),
                "{err}"
            );
            assert_eq!(
                std::fs::read(&out).unwrap(),
                std::fs::read(&reference).unwrap()
            );
            assert_eq!(std::fs::read(&library).unwrap(), original, "{mode}, {file}");
            assert_eq!(cache_entries(h), entries);
            // A sound entry is reused without a word.
            let quiet = simulate(h, &fmu, &out, flags);
            assert!(!stderr(&quiet).contains("damaged"), "{}", stderr(&quiet));
        }
    }
}

// -- cache clean removes only its own entries ----------------------------------

#[test]
fn cache_clean_removes_what_tclrl_cached_and_nothing_of_the_users() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = fixture(h, |x| x);
    // The cache is a user's project directory (TCLRL_CACHE_DIR=.): an FMU
    // of theirs in fmus/ (one even named like an export), data in
    // unpacked/, a Modelica file in sources/, a README.
    let cache = h.join("cache");
    let users: Vec<PathBuf> = [
        "fmus/MyModel.fmu",
        "fmus/MyModel-0123456789abcdef.fmu",
        "unpacked/mydata/table.csv",
        "sources/Mine.mo",
        "sources/TCLGrid-0123456789abcdef.mo",
        "README.md",
    ]
    .iter()
    .map(|p| cache.join(p))
    .collect();
    for p in &users {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        if p.extension().is_some_and(|e| e == "fmu") {
            std::fs::copy(&fmu, p).unwrap();
        } else {
            std::fs::write(p, b"the user's").unwrap();
        }
    }
    // What tclrl puts there: an unpacked FMU, an exported Modelica model.
    let run_out = simulate(h, &fmu, &h.join("out.csv"), &[]);
    assert!(run_out.status.success(), "{}", stderr(&run_out));
    ok(h, &["env", "check", "examples/cartpole/env.toml"]);
    let exported: Vec<PathBuf> = std::fs::read_dir(cache.join("fmus"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| !users.contains(p))
        .collect();
    assert_eq!(exported.len(), 1, "{exported:?}");
    // The fixture's and the exported model's (run in process by env check).
    assert_eq!(cache_entries(h).len(), 2);

    let out = ok(h, &["cache", "clean"]);
    let text = stdout(&out);
    assert!(
        text.contains("removed 2 unpacked FMU(s) and 1 exported file(s)"),
        "{text}"
    );
    assert!(
        text.contains("left 5 file(s) tclrl did not write"),
        "{text}"
    );
    for p in &users {
        assert_eq!(
            std::fs::read(p).unwrap(),
            if p.extension().is_some_and(|e| e == "fmu") {
                std::fs::read(&fmu).unwrap()
            } else {
                b"the user's".to_vec()
            },
            "{}",
            p.display()
        );
    }
    assert!(cache_entries(h).is_empty());
    assert!(!exported[0].exists());
    // Again: nothing of tclrl's left, the user's files still listed.
    let text = stdout(&ok(h, &["cache", "clean"]));
    assert!(
        text.contains("removed 0 unpacked FMU(s) and 0 exported file(s)"),
        "{text}"
    );
}

// -- archives -------------------------------------------------------------------

/// The fixture FMU rewritten with two entries named `resources/a.txt`,
/// holding `first` and `second`: written as `a.txt` and `b.txt`, then the
/// second renamed in the raw bytes (local header and central directory).
fn with_duplicate(dir: &Path, fmu: &Path, first: &[u8], second: &[u8]) -> PathBuf {
    let path = dir.join("dup.fmu");
    let mut zip_in = zip::ZipArchive::new(std::fs::File::open(fmu).unwrap()).unwrap();
    let mut zip_out = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    for i in 0..zip_in.len() {
        let mut e = zip_in.by_index(i).unwrap();
        let mut bytes = Vec::new();
        e.read_to_end(&mut bytes).unwrap();
        zip_out.start_file(e.name(), opts).unwrap();
        zip_out.write_all(&bytes).unwrap();
    }
    for (name, bytes) in [("resources/a.txt", first), ("resources/b.txt", second)] {
        zip_out.start_file(name, opts).unwrap();
        zip_out.write_all(bytes).unwrap();
    }
    zip_out.finish().unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let (from, to) = (b"resources/b.txt", b"resources/a.txt");
    let at: Vec<usize> = (0..bytes.len() - from.len())
        .filter(|&i| &bytes[i..i + from.len()] == from)
        .collect();
    assert_eq!(at.len(), 2, "local header and central directory");
    for i in at {
        bytes[i..i + to.len()].copy_from_slice(to);
    }
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn identical_duplicate_entries_run_with_one_warning_and_conflicting_ones_are_refused() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = fixture(h, |x| x);
    let same = with_duplicate(h, &fmu, b"the same", b"the same");
    for flags in [&[][..], &["--in-process"][..]] {
        let out = simulate(h, &same, &h.join("out.csv"), flags);
        let err = stderr(&out);
        assert!(out.status.success(), "{err}");
        let warned = lines_with(&err, "warning");
        assert_eq!(warned.len(), 1, "{err}");
        assert!(warned[0].contains("1 warning in the archive"), "{err}");
        assert!(warned[0].contains("tclrl fmu validate"), "{err}");
    }
    let validate = run(h, &["fmu", "validate", s(&same)], &[]);
    assert!(
        stdout(&validate).contains("\"resources/a.txt\" is stored more than once"),
        "{}",
        stdout(&validate)
    );
    let conflicting = with_duplicate(h, &fmu, b"the same", b"but other");
    for args in [
        vec!["fmu", "info", s(&conflicting)],
        vec!["fmu", "simulate", s(&conflicting), "--out", "x.csv"],
    ] {
        let err = fails(h, &args, &[]);
        assert!(
            err.contains("resources/a.txt")
                && err.contains("duplicate entry name (the copies differ)"),
            "{err}"
        );
    }
}

#[test]
fn an_archive_bomb_is_refused_naming_the_limit_not_a_library_option() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = fixture(h, |x| x);
    // The source's declared size raised to 2 GiB in the central directory.
    let mut bytes = std::fs::read(&fmu).unwrap();
    let name = b"sources/first_order.c";
    let header = (0..bytes.len() - 46)
        .find(|&i| {
            &bytes[i..i + 4] == b"PK\x01\x02"
                && bytes.get(i + 46..i + 46 + name.len()) == Some(&name[..])
        })
        .unwrap();
    bytes[header + 24..header + 28].copy_from_slice(&(2u32 << 30).to_le_bytes());
    let bomb = h.join("bomb.fmu");
    std::fs::write(&bomb, bytes).unwrap();
    for args in [
        vec!["fmu", "info", s(&bomb)],
        vec!["fmu", "simulate", s(&bomb), "--out", "x.csv"],
    ] {
        let err = fails(h, &args, &[]);
        assert!(err.contains("more than the limit of 1 GiB"), "{err}");
        assert!(err.contains("refused"), "{err}");
        assert!(!err.contains("OpenOptions"), "{err}");
    }
}

// -- model descriptions ---------------------------------------------------------------

#[test]
fn a_hundred_thousand_attributes_on_one_element_are_refused_with_the_element_and_line() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let attributes: String = (0..100_000).map(|i| format!(" a{i}=\"1\"")).collect();
    let fmu = fixture(h, |x| {
        x.replacen(
            "<ScalarVariable name=\"k\"",
            &format!("<ScalarVariable{attributes} name=\"k\""),
            1,
        )
    });
    for command in ["info", "validate"] {
        let out = run(h, &["fmu", command, s(&fmu)], &[]);
        assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
        let text = format!("{}{}", stdout(&out), stderr(&out));
        assert!(
            text.contains("<ScalarVariable> has more than 1000 attributes"),
            "{command}: {}",
            &text[..text.len().min(2000)]
        );
        assert!(
            text.contains("line 30") || text.contains(":30:"),
            "{command}: {text}"
        );
    }
}

/// The fixture with `n` local variables whose names are not valid
/// structured names: `n` warnings, none fatal.
fn with_warnings(n: usize) -> impl Fn(String) -> String {
    move |x| {
        let vars: String = (0..n)
            .map(|i| {
                format!(
                    "    <ScalarVariable name=\"bad name {i}\" valueReference=\"{}\" \
                     causality=\"local\"><Real/></ScalarVariable>\n",
                    300 + i
                )
            })
            .collect();
        x.replacen(
            "  </ModelVariables>",
            &format!("{vars}  </ModelVariables>"),
            1,
        )
    }
}

/// A small learning problem on the fixture FMU.
fn fixture_env(dir: &Path) -> PathBuf {
    let env = dir.join("env.toml");
    std::fs::write(
        &env,
        r#"fmu = "first_order.fmu"
seed = 3

[time]
step = 0.1
steps = 5

[[action]]
variable = "u"
values = [0.0, 1.0]

[[observation]]
variable = "x"
bins = { strategy = "equal_width", lo = 0.0, hi = 2.0, n = 4 }

[episode]
reward = "-abs(x - 0.5)"

[qlearning]
learning_rate = 0.5
discount = 0.9
exploration_rate = 0.5
exploration_decay = 0.99
decay_every = "step"
initial_q = 0.0

[train]
repeats = 1
train_episodes = 2
test_episodes = 1
smoothing_window = 1
"#,
    )
    .unwrap();
    env
}

#[test]
fn model_description_warnings_are_one_summary_line_none_with_quiet_and_listed_by_info_and_validate()
{
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let fmu = fixture(h, with_warnings(11));
    let env = fixture_env(h);
    for flags in [&["--isolate"][..], &["--in-process"][..]] {
        let mut args = vec!["train", "--env", s(&env), "--threads", "2"];
        args.extend_from_slice(flags);
        let out_dir = h.join(format!("run{}", flags[0]));
        let mut loud = args.clone();
        loud.extend(["--out", s(&out_dir)]);
        let err = stderr(&ok(h, &loud));
        let warned = lines_with(&err, "modelDescription.xml");
        assert_eq!(warned.len(), 1, "{flags:?}: {err}");
        assert!(
            warned[0].contains("11 warnings in modelDescription.xml"),
            "{err}"
        );
        assert!(
            warned[0].contains(&format!("tclrl fmu validate {}", fmu.display())),
            "{err}"
        );
        let quiet_dir = h.join(format!("quiet{}", flags[0]));
        let mut quiet = args.clone();
        quiet.extend(["--out", s(&quiet_dir), "--quiet"]);
        let err = stderr(&ok(h, &quiet));
        assert!(!err.contains("modelDescription.xml"), "{flags:?}: {err}");
    }
    // `fmu simulate` summarises too.
    let out = simulate(h, &fmu, &h.join("out.csv"), &[]);
    assert_eq!(
        lines_with(&stderr(&out), "11 warnings").len(),
        1,
        "{}",
        stderr(&out)
    );
    // `fmu info` and `fmu validate` list every one.
    let info = ok(h, &["fmu", "info", s(&fmu)]);
    assert_eq!(
        lines_with(&stderr(&info), "bad name").len(),
        11,
        "{}",
        stderr(&info)
    );
    let validate = run(h, &["fmu", "validate", s(&fmu)], &[]);
    assert_eq!(lines_with(&stdout(&validate), "bad name").len(), 11);
    assert!(
        stderr(&validate).contains("11 problems found"),
        "{}",
        stderr(&validate)
    );
}

#[test]
fn fmu_validate_prints_one_line_per_problem_and_ends_with_a_newline() {
    let home = tempfile::tempdir().unwrap();
    let h = home.path();
    let newline_in_a_name = |x: String| x.replacen("name=\"k\"", "name=\"k&#10;\"", 1);
    for (name, edit, problems) in [
        (
            "clean",
            Box::new(with_warnings(0)) as Box<dyn Fn(String) -> String>,
            0,
        ),
        ("two", Box::new(with_warnings(2)), 2),
        ("newline", Box::new(newline_in_a_name), 1),
    ] {
        let dir = h.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let fmu = fixture(&dir, edit);
        let out = run(h, &["fmu", "validate", s(&fmu)], &[]);
        let text = stdout(&out);
        let lines: Vec<&str> = text.lines().collect();
        if problems == 0 {
            assert!(out.status.success(), "{text}");
            assert_eq!(lines.len(), 1, "{text}");
        } else {
            assert_eq!(out.status.code(), Some(1));
            assert_eq!(lines.len(), problems, "{name}: {text}");
            assert!(
                lines.iter().all(|l| l.starts_with("modelDescription.xml:")),
                "{text}"
            );
        }
        for (stream, text) in [("stdout", text.clone()), ("stderr", stderr(&out))] {
            assert!(
                text.is_empty() || text.ends_with('\n'),
                "{name} {stream}: {text:?}"
            );
        }
    }
}
