//! End-to-end tests of the `tclrl` binary: export, `fmu info`,
//! `fmu simulate`, `simulate` on both backends, and clear errors.

mod common;

use common::{column, feeder_fmu, read_csv, tclrl, tclrl_ok};

#[test]
fn fmu_info_describes_the_exported_feeder() {
    let out = tclrl_ok(&["fmu", "info", feeder_fmu().to_str().unwrap()]);
    let text = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "FMI Version          2.0",
        "Co-Simulation",
        "TCLGrid.Feeder",
        "linux64",
        "Continuous States    21",
        "k_in",
        "P_total",
        "tcl[20].theta_start",
    ] {
        assert!(text.contains(needle), "`{needle}` missing from:\n{text}");
    }
}

#[test]
fn fmu_simulate_writes_one_row_per_communication_point_with_all_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("k2.csv");
    tclrl_ok(&[
        "fmu",
        "simulate",
        feeder_fmu().to_str().unwrap(),
        "--stop",
        "20",
        "--step",
        "0.5",
        "--input",
        "k_in=7",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (header, rows) = read_csv(&out);
    assert_eq!(header, ["time", "P_total", "P_ref", "v"]);
    assert_eq!(rows.len(), 41);
    let v = column(&out, "v");
    assert!(v.iter().all(|v| (0.9 - 1e-12..=1.1 + 1e-12).contains(v)));
}

#[test]
fn fmu_simulate_follows_an_input_file_like_the_fmu_backend_follows_a_k_schedule() {
    let dir = tempfile::tempdir().unwrap();
    let schedule = dir.path().join("schedule.csv");
    std::fs::write(&schedule, "time,k_in\n0,0\n3,2\n7,0.5\n12,7\n").unwrap();
    let a = dir.path().join("fmu_simulate.csv");
    let b = dir.path().join("simulate_fmu.csv");
    let c = dir.path().join("simulate_native.csv");
    let fmu = feeder_fmu().to_str().unwrap();
    let s = schedule.to_str().unwrap();
    tclrl_ok(&[
        "fmu",
        "simulate",
        fmu,
        "--stop",
        "20",
        "--step",
        "1",
        "--input-file",
        s,
        "--out",
        a.to_str().unwrap(),
    ]);
    for (backend, out) in [("fmu", &b), ("native", &c)] {
        tclrl_ok(&[
            "simulate",
            "--backend",
            backend,
            "--fmu",
            fmu,
            "--stop",
            "20",
            "--step",
            "1",
            "--k-schedule",
            s,
            "--out",
            out.to_str().unwrap(),
        ]);
    }
    for name in ["P_total", "v"] {
        let (xa, xb, xc) = (column(&a, name), column(&b, name), column(&c, name));
        assert_eq!(xa, xb, "{name}: fmu simulate vs simulate --backend fmu");
        let worst = xa
            .iter()
            .zip(&xc)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-8, "{name}: FMU vs native differ by {worst:e}");
    }
}

#[test]
fn simulate_with_temperatures_adds_theta_and_on_columns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t.csv");
    tclrl_ok(&[
        "simulate",
        "--backend",
        "native",
        "--stop",
        "10",
        "--step",
        "1",
        "--k",
        "2",
        "--stochastic",
        "--seed",
        "3",
        "--with-temperatures",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (header, rows) = read_csv(&out);
    assert_eq!(header.len(), 4 + 40);
    assert_eq!(header[4], "theta_1");
    assert_eq!(header[43], "on_20");
    assert_eq!(rows.len(), 11);
}

#[test]
fn simulate_names_an_unknown_parameter_alike_on_both_backends() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = feeder_fmu();
    let errors: Vec<String> = ["native", "fmu"]
        .into_iter()
        .map(|backend| {
            let out = tclrl(&[
                "simulate",
                "--backend",
                backend,
                "--fmu",
                fmu.to_str().unwrap(),
                "--stop",
                "1",
                "--step",
                "1",
                "--set",
                "tcl3.thta_a=1",
                "--out",
                dir.path().join("x.csv").to_str().unwrap(),
            ]);
            assert!(!out.status.success());
            String::from_utf8_lossy(&out.stderr).trim().to_string()
        })
        .collect();
    assert_eq!(
        errors[0],
        "error: unknown parameter `tcl3.thta_a` (did you mean `tcl3.theta_a`, `tcl3.theta_max`, \
         `tcl3.theta_start`?)"
    );
    assert_eq!(errors[0], errors[1]);
    assert!(!dir.path().join("x.csv").exists());
}

#[test]
fn simulate_steps_on_the_grid_of_fmu_simulate_to_stop_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = feeder_fmu();
    for backend in ["native", "fmu"] {
        let out = dir.path().join(format!("{backend}.csv"));
        tclrl_ok(&[
            "simulate",
            "--backend",
            backend,
            "--fmu",
            fmu.to_str().unwrap(),
            "--stop",
            "2",
            "--step",
            "0.7",
            "--k",
            "2",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(column(&out, "time"), [0.0, 0.7, 1.4, 2.0], "{backend}");
    }
}

#[test]
fn opening_a_file_that_is_not_an_fmu_fails_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let bogus = dir.path().join("bogus.fmu");
    std::fs::write(&bogus, b"this is not a zip archive").unwrap();
    let out = tclrl(&["fmu", "info", bogus.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bogus.fmu") && err.to_lowercase().contains("zip"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn unknown_variable_names_get_suggestions() {
    let dir = tempfile::tempdir().unwrap();
    let out = tclrl(&[
        "fmu",
        "simulate",
        feeder_fmu().to_str().unwrap(),
        "--stop",
        "1",
        "--step",
        "1",
        "--output",
        "P_totl",
        "--out",
        dir.path().join("x.csv").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("P_totl") && err.contains("P_total"), "{err}");
}

#[test]
fn export_rejects_an_array_modifier_without_each_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let mo = dir.path().join("Bad.mo");
    std::fs::write(
        &mo,
        "model C\n  parameter Real k = 1;\n  Real x(start = 1);\nequation\n  der(x) = -k * x;\nend C;\nmodel Bad\n  C c[3](k = 2);\nend Bad;\n",
    )
    .unwrap();
    let out = tclrl(&[
        "export",
        mo.to_str().unwrap(),
        "--model",
        "Bad",
        "-o",
        dir.path().join("Bad.fmu").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(":8:") && err.contains("needs `each`"), "{err}");
    assert!(!dir.path().join("Bad.fmu").exists());
}

#[test]
fn a_feeder_of_another_size_exported_with_param_runs_on_the_fmu_backend() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = dir.path().join("Feeder5.fmu");
    let mo = common::root().join("modelica/TCLGrid.mo");
    tclrl_ok(&[
        "export",
        mo.to_str().unwrap(),
        "--model",
        "TCLGrid.Feeder",
        "--param",
        "n=5",
        "-o",
        fmu.to_str().unwrap(),
    ]);
    let info = String::from_utf8(tclrl_ok(&["fmu", "info", fmu.to_str().unwrap()]).stdout).unwrap();
    assert!(info.contains("Continuous States    6"), "{info}");
    for backend in ["fmu", "native"] {
        let csv = dir.path().join(format!("{backend}.csv"));
        let mut args = vec![
            "simulate",
            "--backend",
            backend,
            "--stop",
            "20",
            "--step",
            "1",
            "--k",
            "2",
        ];
        args.extend([
            "--with-temperatures",
            "--set",
            "tcl2.C=3.0",
            "--out",
            csv.to_str().unwrap(),
        ]);
        if backend == "fmu" {
            args.extend(["--fmu", fmu.to_str().unwrap()]);
        } else {
            args.extend(["--tcls", "5"]);
        }
        tclrl_ok(&args);
        let (header, rows) = read_csv(&csv);
        assert!(
            header.contains(&"theta_5".to_string()) && !header.contains(&"theta_6".to_string())
        );
        assert_eq!(rows.len(), 21);
        // 0.06 p.u. per TCL
        assert!((column(&csv, "P_ref")[0] - 0.3).abs() < 1e-12);
    }
    for (param, message) in [
        ("n=abc", "needs an Integer"),
        ("m=3", "no structural parameter `m`"),
        ("n=0", "between 1 and"),
    ] {
        let out = tclrl(&[
            "export",
            mo.to_str().unwrap(),
            "--model",
            "TCLGrid.Feeder",
            "--param",
            param,
            "-o",
            dir.path().join("bad.fmu").to_str().unwrap(),
        ]);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(message), "{param}: {err}");
        assert!(!dir.path().join("bad.fmu").exists());
    }
}

/// The feeder settings of baseline/sweep/train are the paper's, for 20
/// TCLs; on a feeder of another size (an FMU exported with --param n=...,
/// or the native model with --tcls) the reference power and the power bins
/// scale with n, and both backends give the same episodes. A model that is
/// not a feeder is refused with a pointer to --env.
#[test]
fn experiments_on_a_feeder_of_another_size_scale_the_reference_and_agree_across_backends() {
    let dir = tempfile::tempdir().unwrap();
    let fmu = dir.path().join("Feeder40.fmu");
    let mo = common::root().join("modelica/TCLGrid.mo");
    tclrl_ok(&[
        "export",
        mo.to_str().unwrap(),
        "--model",
        "TCLGrid.Feeder",
        "--param",
        "n=40",
        "-o",
        fmu.to_str().unwrap(),
    ]);
    let mut mse = Vec::new();
    for backend in ["fmu", "native"] {
        let out = dir.path().join(format!("train-{backend}"));
        let mut args = vec![
            "train",
            "--backend",
            backend,
            "--set",
            "repeats=1",
            "--set",
            "train_episodes=3",
            "--set",
            "test_episodes=2",
            "--set",
            "competing.select_episodes=2",
            "--threads",
            "1",
            "--seed",
            "5",
            "-q",
            "--out",
            out.to_str().unwrap(),
        ];
        if backend == "fmu" {
            args.extend(["--fmu", fmu.to_str().unwrap()]);
        } else {
            args.extend(["--tcls", "40"]);
        }
        tclrl_ok(&args);
        let traj = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| {
                p.file_name()
                    .unwrap()
                    .to_string_lossy()
                    .starts_with("trajectory")
            })
            .expect("a trajectory file");
        // 0.06 p.u. per TCL: 2.4 for 40 (1.2 for the paper's 20)
        let p_ref = column(&traj, "P_ref");
        assert!((p_ref[0] - 2.4).abs() < 1e-12, "{backend}: {p_ref:?}");
        let episodes = out.join("episodes.csv");
        mse.push(column(&episodes, "mse"));
    }
    assert_eq!(mse[0].len(), mse[1].len());
    for (f, n) in mse[0].iter().zip(&mse[1]) {
        assert!((f - n).abs() <= 1e-6 * n.abs().max(1e-3), "{f} vs {n}");
    }
    // --tcls is the native backend's
    let out = tclrl(&[
        "baseline",
        "--backend",
        "fmu",
        "--fmu",
        fmu.to_str().unwrap(),
        "--tcls",
        "40",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--tcls is for the native backend"));
    // not a feeder
    let fixture = common::fixture_fmu(dir.path(), "first_order", &[], |x| x);
    let out = tclrl(&[
        "baseline",
        "--backend",
        "fmu",
        "--fmu",
        fixture.to_str().unwrap(),
        "--out",
        dir.path().join("not-a-feeder").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not a feeder") && err.contains("--env"),
        "{err}"
    );
}

/// An FMU from "another tool": the importer's hand-written C fixture
/// (compiled here with the system C compiler, packaged with its committed
/// modelDescription.xml), stepped by `tclrl fmu simulate` with parameters
/// set on the command line; its RK4 solution must match
/// y = gain * x0 * exp(-k t).
#[test]
fn fmu_simulate_steps_a_hand_written_fixture_fmu_to_its_known_solution() {
    let dir = tempfile::tempdir().unwrap();
    let fixtures = common::root().join("crates/fmi2/tests/fixtures");
    let so = dir.path().join("first_order.so");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let status = std::process::Command::new(cc)
        .args(["-O2", "-shared", "-fPIC", "-o"])
        .arg(&so)
        .arg(fixtures.join("first_order.c"))
        .arg("-lm")
        .status()
        .expect("running the C compiler");
    assert!(status.success());
    let fmu = dir.path().join("first_order.fmu");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&fmu).unwrap());
    let opts = zip::write::SimpleFileOptions::default();
    zip.start_file("modelDescription.xml", opts).unwrap();
    std::io::copy(
        &mut std::fs::File::open(fixtures.join("first_order.xml")).unwrap(),
        &mut zip,
    )
    .unwrap();
    zip.start_file("binaries/linux64/first_order.so", opts)
        .unwrap();
    std::io::copy(&mut std::fs::File::open(&so).unwrap(), &mut zip).unwrap();
    zip.finish().unwrap();

    let out = dir.path().join("y.csv");
    tclrl_ok(&[
        "fmu",
        "simulate",
        fmu.to_str().unwrap(),
        "--stop",
        "5",
        "--step",
        "0.1",
        "--set",
        "k=0.7",
        "--set",
        "x0=2",
        "--set",
        "gain=3",
        "--output",
        "y,steps",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (t, y) = (column(&out, "time"), column(&out, "y"));
    assert_eq!(t.len(), 51);
    for (t, y) in t.iter().zip(&y) {
        let exact = 3.0 * 2.0 * (-0.7 * t).exp();
        assert!((y - exact).abs() < 1e-9, "t = {t}: y = {y}, exact {exact}");
    }
    assert_eq!(column(&out, "steps").last(), Some(&50.0));
}
