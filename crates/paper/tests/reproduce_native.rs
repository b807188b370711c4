//! End to end: `reproduce` in quick mode on the native feeder, then the
//! written report is checked, every figure it links to must exist and every
//! document it cites must be in the repository.

mod common;

use std::path::Path;

use agent::NoProgress;
use paper::{check_report, reproduce, ReproduceOptions, ReproduceSummary};
use simulator::{SimError, Simulator};
use tcl_model::NativeFeeder;

fn feeder() -> Result<Box<dyn Simulator>, SimError> {
    Ok(Box::new(NativeFeeder::new(20)))
}

/// Relative link targets `](target)` of a markdown document.
fn links(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = md;
    while let Some(i) = rest.find("](") {
        rest = &rest[i + 2..];
        if let Some(j) = rest.find(')') {
            let target = &rest[..j];
            if !target.starts_with('#') && !target.contains("://") {
                out.push(target.to_string());
            }
            rest = &rest[j..];
        }
    }
    out
}

#[test]
fn quick_reproduction_on_native_backend_writes_a_complete_report_with_its_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("repro");
    let opts = ReproduceOptions {
        quick: true,
        seed: 11,
        threads: 2,
        out_dir: out.clone(),
        backend: "native".into(),
        mode: agent::Mode::Fresh,
        force: false,
        simulator: agent::SimulatorIdentity::new("native-feeder"),
    };
    let s = reproduce(&opts, &feeder, &NoProgress).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    check_report(&md).unwrap();
    assert!(md.contains("**native**"));
    assert!(md.contains("Quick mode"));

    // Every linked figure (PNG and SVG) exists, and there are figures for
    // training curves, behaviour, box plots and the RPL dependence.
    let targets = links(&md);
    assert!(targets.len() > 30, "{targets:?}");
    for t in &targets {
        assert!(out.join(t).is_file(), "report links to missing {t}");
    }
    for needle in [
        "training_curve.png",
        "behaviour.png",
        "test_mse_boxplot.png",
        "rpl_dependence_boxplot.png",
        "table4_boxplot.png",
    ] {
        assert!(
            targets.iter().any(|t| t.ends_with(needle)),
            "no figure {needle}"
        );
    }

    // The documents it cites (the model's specification) are in the
    // repository, with the sections they name.
    let cited = common::md_citations(&md);
    let missing = common::missing_citations(&cited);
    assert!(missing.is_empty(), "report.md cites: {missing:?}");
    assert!(cited.iter().any(|c| c.path == "docs/model.md"), "{cited:?}");

    // Every experiment ran (or reused an identical one) into its own dir.
    assert_eq!(s.table1.len(), 4);
    assert_eq!(s.rpl_dependence.len(), 7);
    assert_eq!(s.table4.len(), 12);
    for e in &s.experiments {
        let d = out.join(&e.dir);
        match &e.reused_from {
            None => {
                assert!(e.episodes > 0, "{}", e.dir);
                assert!(
                    d.join("config.toml").is_file() || d.join("sweep/config.toml").is_file(),
                    "{} has no config.toml",
                    e.dir
                );
            }
            Some(from) => assert!(out.join(from).is_dir()),
        }
    }
    // Quick mode: the sizes of Scale::quick.
    assert_eq!(s.table2.baseline.n, 10);
    assert_eq!(s.qlearning[4].ql.n, 2 * 10);
    assert_eq!(s.generalisation.ql_test_mse.len(), 20);

    // summary.json round-trips; the numbers are the ones in the report.
    let back: ReproduceSummary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(back, s);
    let main = &s.qlearning[4];
    assert!(md.contains(&format!("{:.4}", main.ql.median)));
    assert!(Path::new(&s.report).ends_with("report.md"));

    // The same report with a table removed or a NaN put in fails the check.
    let broken = md.replace("## Table 4", "## Table four");
    assert!(check_report(&broken).is_err());
    let first_number = format!("| {:.4} |", s.table1[0].baseline.median);
    assert!(md.contains(&first_number), "{first_number}");
    assert!(check_report(&md.replacen(&first_number, "| NaN |", 1)).is_err());
}
