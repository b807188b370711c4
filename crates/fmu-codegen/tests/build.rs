//! Generation and packaging: determinism, model description content, errors.

mod common;

use std::io::Read;

use common::*;
use fmu_codegen::ir::{Assignment, Expr, VarId, VarKind};
use fmu_codegen::{build_fmu, generate_sources, BuildOptions, CodegenError};

fn zip_names(path: &std::path::Path) -> Vec<String> {
    let f = std::fs::File::open(path).unwrap();
    let z = zip::ZipArchive::new(f).unwrap();
    z.file_names().map(str::to_string).collect()
}

#[test]
fn building_the_same_model_twice_gives_identical_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.fmu"), dir.path().join("b.fmu"));
    let m = hysteresis();
    let ra = build_fmu(&m, &a, &BuildOptions::default()).unwrap();
    let rb = build_fmu(&m, &b, &BuildOptions::default()).unwrap();
    assert_eq!(ra.guid, rb.guid);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn fmu_archive_has_sorted_entries_binary_sources_and_description() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.fmu");
    build_fmu(&decay(), &p, &BuildOptions::default()).unwrap();
    let names = zip_names(&p);
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(names, sorted);
    for n in [
        "binaries/linux64/Decay.so",
        "modelDescription.xml",
        "sources/fmu_runtime.c",
        "sources/model.c",
        "sources/fmu_runtime.h",
        "sources/fmu_fmi2.h",
    ] {
        assert!(names.iter().any(|x| x == n), "missing {n} in {names:?}");
    }
    let mut z = zip::ZipArchive::new(std::fs::File::open(&p).unwrap()).unwrap();
    let e = z.by_name("modelDescription.xml").unwrap();
    assert_eq!(e.last_modified().map(|d| d.year()), Some(1980));
}

#[test]
fn different_models_get_different_guids() {
    let a = generate_sources(&decay()).unwrap();
    let mut m = decay();
    m.guid_seed.push('!');
    let b = generate_sources(&m).unwrap();
    assert_ne!(a.guid, b.guid);
    assert_eq!(a.guid.len(), 38);
}

#[test]
fn model_description_declares_variables_structure_and_no_date() {
    let g = generate_sources(&hysteresis()).unwrap();
    let md = &g.model_description;
    assert!(!md.contains("generationDateAndTime"));
    assert!(md.contains(&format!("guid=\"{}\"", g.guid)));
    assert!(md.contains("numberOfEventIndicators=\"2\""));
    assert!(md.contains("<File name=\"model.c\"/>"));
    assert!(md.contains("name=\"der(x)\""));
    assert!(md.contains("derivative=\"6\""), "{md}");
    assert!(md.contains("<Category name=\"logEvents\""));
    assert!(md.contains("<Derivatives>"));
    assert_eq!(g.n_states, 1);
    assert_eq!(g.n_event_indicators, 2);
    assert_eq!(g.n_variables, 8);
}

#[test]
fn discrete_variable_assigned_outside_when_is_rejected() {
    let mut m = hysteresis();
    let on = m
        .variables
        .iter()
        .position(|v| v.kind == VarKind::Discrete)
        .unwrap();
    m.assignments.push(Assignment {
        target: VarId(on),
        value: Expr::Boolean(true),
    });
    let err = generate_sources(&m).unwrap_err();
    assert!(
        matches!(err, CodegenError::InvalidModel(ref s) if s.contains("outside a when")),
        "{err}"
    );
}

#[test]
fn state_without_derivative_is_rejected() {
    let mut m = decay();
    m.derivatives.clear();
    let err = generate_sources(&m).unwrap_err();
    assert!(err.to_string().contains("has no derivative"), "{err}");
}

#[test]
fn unsorted_assignments_are_rejected() {
    let mut b = Builder::new("Unsorted");
    let x = b.state("x", num(0.0), false);
    let y = VarId(2);
    b.alg("z", var(y), true);
    b.alg("y", var(x), false);
    b.der(x, num(1.0));
    let err = generate_sources(&b.m).unwrap_err();
    assert!(err.to_string().contains("before it is assigned"), "{err}");
}

#[test]
fn missing_compiler_is_reported_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let opts = BuildOptions {
        cc: Some("/nonexistent/cc-xyz".into()),
        ..BuildOptions::default()
    };
    let err = build_fmu(&decay(), &dir.path().join("x.fmu"), &opts).unwrap_err();
    assert!(
        matches!(err, CodegenError::CompilerNotFound { .. }),
        "{err}"
    );
    assert!(!dir.path().join("x.fmu").exists());
}

#[test]
fn compiler_errors_include_the_compiler_output() {
    let dir = tempfile::tempdir().unwrap();
    let opts = BuildOptions {
        opt_level: "-fno-such-flag-xyz".into(),
        ..BuildOptions::default()
    };
    let err = build_fmu(&decay(), &dir.path().join("x.fmu"), &opts).unwrap_err();
    match err {
        CodegenError::CompileFailed { stderr, .. } => assert!(stderr.contains("no-such-flag")),
        e => panic!("unexpected {e}"),
    }
}

#[test]
fn feeder_exports_with_20_tcls() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("Feeder.fmu");
    let t0 = std::time::Instant::now();
    let r = build_fmu(&feeder(), &p, &BuildOptions::default()).unwrap();
    let total = t0.elapsed().as_secs_f64();
    eprintln!(
        "feeder export: {total:.3} s total, {:.3} s compile; {} states, {} indicators, {} variables",
        r.compile_seconds, r.n_states, r.n_event_indicators, r.n_variables
    );
    assert_eq!(r.n_states, 21);
    assert_eq!(r.n_event_indicators, 43);
    let mut z = zip::ZipArchive::new(std::fs::File::open(&p).unwrap()).unwrap();
    let mut md = String::new();
    z.by_name("modelDescription.xml")
        .unwrap()
        .read_to_string(&mut md)
        .unwrap();
    for name in [
        "k_in",
        "P_total",
        "P_ref",
        "tcl[7].C",
        "tcl[20].on",
        "der(tcl[3].theta)",
    ] {
        assert!(md.contains(&format!("name=\"{name}\"")), "missing {name}");
    }
    if let Ok(dump) = std::env::var("FMU_CODEGEN_DUMP") {
        for (name, m) in [
            ("Feeder", feeder()),
            ("Decay", decay()),
            ("Hysteresis", hysteresis()),
            ("TimeEvent", time_event()),
            ("FirstOrder", first_order()),
        ] {
            build_fmu(
                &m,
                &std::path::Path::new(&dump).join(format!("{name}.fmu")),
                &BuildOptions::default(),
            )
            .unwrap();
        }
    }
}

#[test]
fn generated_sources_compile_standalone_without_warnings() {
    let g = generate_sources(&feeder()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for f in &g.files {
        std::fs::write(dir.path().join(&f.name), &f.contents).unwrap();
    }
    for c_file in ["fmu_runtime.c", "model.c"] {
        let out = std::process::Command::new("cc")
            .args([
                "-std=c99",
                "-Wall",
                "-Wextra",
                "-pedantic",
                "-Werror",
                "-O1",
                "-c",
                c_file,
            ])
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{c_file}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
