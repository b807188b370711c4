//! `tclrl reproduce --quick` on the FMU backend (the paper's pipeline over
//! the Modelica FMU, at CI size): it must write a report whose every table is
//! filled and whose every linked figure exists.

mod common;

use common::{feeder_fmu, tclrl_ok};

#[test]
fn quick_reproduction_on_the_fmu_writes_a_complete_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("paper");
    tclrl_ok(&[
        "reproduce",
        "--quick",
        "--backend",
        "fmu",
        "--fmu",
        feeder_fmu().to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    if let Err(problems) = paper::check_report(&report) {
        panic!("report.md is incomplete:\n{}", problems.join("\n"));
    }
    for table in [
        "## Table 1",
        "## Table 2",
        "## Table 4",
        "## Dependence on the RPL",
    ] {
        assert!(report.contains(table), "missing `{table}`");
    }
    // Every embedded figure exists, as PNG and SVG.
    let mut figures = 0;
    for line in report.lines().filter(|l| l.starts_with("![")) {
        let link = &line[line.find("](").unwrap() + 2..line.rfind(')').unwrap()];
        assert!(out.join(link).is_file(), "missing figure {link}");
        assert!(
            out.join(link.replace(".png", ".svg")).is_file(),
            "missing SVG of {link}"
        );
        figures += 1;
    }
    assert!(figures >= 5, "only {figures} figures embedded");
}
