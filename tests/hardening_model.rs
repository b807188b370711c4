//! End to end, the hostile pass of the feeder's checks on every backend and
//! size, NaN refused where it is read, Modelica sources that must not export.

mod common;

use std::path::{Path, PathBuf};

use common::hostile::{fails, ok, run, s, stderr};
use common::{feeder_fmu, root};

/// `examples/feeder/env.toml` with `edits` (from, to) applied, written to
/// `dir/name`.
fn feeder_env(dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(root().join("examples/feeder/env.toml")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{from:?} is not in the feeder's file");
        text = text.replacen(from, to, 1);
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// `[parameters]` of the feeder's file with `line` added.
fn with_parameter(line: &str) -> String {
    format!("[parameters]\n{line}\n")
}

/// The feeder FMU of 200 TCLs, exported once per test binary.
fn feeder_fmu_200() -> &'static Path {
    let n = 200;
    static FMU: std::sync::OnceLock<(tempfile::TempDir, PathBuf)> = std::sync::OnceLock::new();
    let (_, path) = FMU.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let fmu = dir.path().join(format!("Feeder_n{n}.fmu"));
        common::tclrl_ok(&[
            "export",
            "modelica/TCLGrid.mo",
            "--model",
            "TCLGrid.Feeder",
            "--param",
            &format!("n={n}"),
            "-o",
            s(&fmu),
        ]);
        (dir, fmu)
    });
    path
}

#[test]
fn the_feeder_fmu_refuses_the_parameters_the_native_feeder_refuses() {
    let home = tempfile::tempdir().unwrap();
    let fmu = s(feeder_fmu()).to_string();
    let cases: [(&str, String, &[&str]); 5] = [
        (
            "capacitance",
            with_parameter("\"tcl*.C\" = -1.0"),
            &["parameters.\"tcl*.C\" = -1", "`tcl[1].C`", "must be > 0"],
        ),
        (
            "dead_band",
            with_parameter("\"tcl[3].theta_min\" = 21.0"),
            &["`tcl[3].theta_max`", "tcl[3].theta_min = 21"],
        ),
        (
            "voltage_limits",
            with_parameter("v_min = 1.2"),
            &["parameters.\"v_min\" = 1.2", "`v_max`", "v_min = 1.2"],
        ),
        (
            "conductance",
            with_parameter("\"tcl*.g0\" = 0.0"),
            &["`tcl[1].g0`", "must be > 0"],
        ),
        (
            "reference",
            "P_ref_height = -1.2\n".to_string(),
            &["parameters.\"P_ref_height\" = -1.2", "cannot be negative"],
        ),
    ];
    for (name, edit, expected) in &cases {
        let from = if *name == "reference" {
            "P_ref_height = 1.2\n"
        } else {
            "[parameters]\n"
        };
        let env = feeder_env(home.path(), &format!("{name}.toml"), &[(from, edit)]);
        for backend in [&[][..], &["--fmu", &fmu][..]] {
            let out = home.path().join(format!("out_{name}_{}", backend.len()));
            let mut args = vec!["train", "--env", s(&env), "--out", s(&out)];
            args.extend(backend.iter().copied());
            let e = fails(home.path(), &args, &[]);
            for part in *expected {
                assert!(e.contains(part), "{name} {backend:?}: no {part:?} in\n{e}");
            }
            assert!(
                !out.join("episodes.csv").exists(),
                "{name} {backend:?}: a run took place"
            );
        }
        // and `env check` says the same before any run
        let e = fails(home.path(), &["env", "check", s(&env), "--fmu", &fmu], &[]);
        assert!(e.contains(expected[0]), "env check {name}:\n{e}");
    }
}

#[test]
fn every_tcl_of_a_larger_feeder_is_checked_on_both_backends() {
    let home = tempfile::tempdir().unwrap();
    let fmu = feeder_fmu_200();
    let env = feeder_env(
        home.path(),
        "big.toml",
        &[("[parameters]\n", &with_parameter("\"tcl[150].C\" = -2.0"))],
    );
    let e = fails(
        home.path(),
        &["env", "check", s(&env), "--fmu", s(fmu)],
        &[],
    );
    assert!(e.contains("`tcl[150].C`") && e.contains("-2"), "{e}");
    // the feeder's own command, on the FMU and on the native model
    let csv = home.path().join("big.csv");
    let simulate = |backend: &[&str]| {
        let mut args = vec![
            "simulate",
            "--stop",
            "2",
            "--step",
            "1",
            "--set",
            "tcl[150].C=-2",
            "--out",
            s(&csv),
        ];
        args.extend(backend);
        fails(home.path(), &args, &[])
    };
    for backend in [
        &["--backend", "fmu", "--fmu", s(fmu)][..],
        &["--backend", "native", "--tcls", "200"][..],
    ] {
        let e = simulate(backend);
        assert!(e.contains("`tcl[150].C`"), "{backend:?}: {e}");
        assert!(!csv.exists(), "{backend:?}: an output was written");
    }
    // sensible values still run
    let ok_env = feeder_env(
        home.path(),
        "fine.toml",
        &[("[parameters]\n", &with_parameter("\"tcl[150].C\" = 2.5"))],
    );
    ok(home.path(), &["env", "check", s(&ok_env), "--fmu", s(fmu)]);
}

#[test]
fn a_drawn_value_without_physical_sense_ends_the_run_naming_it() {
    let home = tempfile::tempdir().unwrap();
    let fmu = s(feeder_fmu()).to_string();
    // a range whose bound is unphysical is refused before any run
    let range = feeder_env(
        home.path(),
        "range.toml",
        &[(
            "\"tcl*.u\" = { uniform = [0.0, 1.0] }\n",
            "\"tcl*.C\" = { uniform = [-1.0, 2.0] }\n",
        )],
    );
    let e = fails(
        home.path(),
        &["env", "check", s(&range), "--fmu", &fmu],
        &[],
    );
    assert!(
        e.contains("randomize.\"tcl*.C\"") && e.contains("the lower bound -1"),
        "{e}"
    );
    // a normal distribution can draw anything: the draw ends the run
    let normal = feeder_env(
        home.path(),
        "normal.toml",
        &[(
            "\"tcl*.u\" = { uniform = [0.0, 1.0] }\n",
            "\"tcl*.C\" = { normal = [2.0, 5.0] }\n",
        )],
    );
    for extra in [&[][..], &["--isolate"][..]] {
        let out = home.path().join(format!("out{}", extra.len()));
        let mut args = vec![
            "baseline",
            "--env",
            s(&normal),
            "--fmu",
            &fmu,
            "--set",
            "baseline.episodes=3",
            "--out",
            s(&out),
        ];
        args.extend(extra);
        let e = fails(home.path(), &args, &[]);
        assert!(
            e.contains("for `tcl[") && e.contains("].C`: must be > 0"),
            "{extra:?}: {e}"
        );
    }
}

#[test]
fn a_class_that_inherits_from_itself_is_not_exported() {
    let home = tempfile::tempdir().unwrap();
    let cases = [
        (
            "model Rec\n  extends Rec;\n  Real x(start = 1, fixed = true);\nequation\n  der(x) = -x;\nend Rec;\n",
            "Rec",
            "Rec.mo:2: class `Rec` extends itself",
        ),
        (
            "model A\n  extends B;\nend A;\nmodel B\n  extends A;\n  Real x(start = 1, fixed = true);\nequation\n  der(x) = -x;\nend B;\n",
            "A",
            "Rec.mo:5: cyclic inheritance: `A` extends `B` extends `A`",
        ),
    ];
    for (source, class, expected) in cases {
        let mo = home.path().join("Rec.mo");
        std::fs::write(&mo, source).unwrap();
        let fmu = home.path().join("Rec.fmu");
        let e = fails(
            home.path(),
            &["export", s(&mo), "--model", class, "-o", s(&fmu)],
            &[],
        );
        assert!(e.contains(expected), "{e}");
        assert!(!fmu.exists(), "an FMU was written");
    }
}

#[test]
fn modelica_errors_carry_no_terminal_escapes_when_stderr_is_captured() {
    let home = tempfile::tempdir().unwrap();
    let mo = home.path().join("Bad.mo");
    std::fs::write(&mo, "model A\n  Real x\nend A;\n").unwrap();
    let fmu = home.path().join("A.fmu");
    let args = ["export", s(&mo), "--model", "A", "-o", s(&fmu)];
    for env in [
        &[][..],
        &[("FORCE_COLOR", "1"), ("CLICOLOR_FORCE", "1")][..],
    ] {
        let out = run(home.path(), &args, env);
        assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
        let e = stderr(&out);
        assert!(e.contains("Bad.mo") && e.contains("syntax error"), "{e}");
        assert!(!e.contains('\u{1b}'), "escape codes in {e:?}");
    }
}
