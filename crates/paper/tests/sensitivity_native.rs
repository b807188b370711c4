//! End to end: `sensitivity` in quick mode on the native feeder; the
//! written `sensitivity.md` passes its completeness check, links its figure
//! and holds every variant, and every document it cites is in the repository.

mod common;

use agent::NoProgress;
use paper::sensitivity::{check_sensitivity_report, variants, FINDINGS};
use paper::{sensitivity, SensitivityOptions};
use simulator::{SimError, Simulator};
use tcl_model::NativeFeeder;

fn feeder() -> Result<Box<dyn Simulator>, SimError> {
    Ok(Box::new(NativeFeeder::new(20)))
}

#[test]
fn quick_sensitivity_study_writes_a_complete_section_with_its_figure() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sens");
    let opts = SensitivityOptions {
        quick: true,
        seed: 5,
        threads: 2,
        out_dir: out.clone(),
        backend: "native".into(),
        mode: agent::Mode::Fresh,
        force: false,
        simulator: agent::SimulatorIdentity::new("native-feeder"),
    };
    let s = sensitivity(&opts, &feeder, &NoProgress).unwrap();
    let md = std::fs::read_to_string(out.join("sensitivity.md")).unwrap();
    check_sensitivity_report(&md).unwrap();
    assert!(md.contains("## How much our choices matter"));
    assert!(md.contains("**Quick mode**"));
    assert!(md.contains("**In plain words.**"));
    let cited = common::md_citations(&md);
    let missing = common::missing_citations(&cited);
    assert!(missing.is_empty(), "sensitivity.md cites: {missing:?}");
    assert!(
        cited.iter().any(|c| c.path == "modelica/README.md"),
        "{cited:?}"
    );
    for stem in ["single", "combined"] {
        for ext in ["png", "svg"] {
            let f = format!("figures/table2_median_vs_k_{stem}.{ext}");
            assert!(out.join(&f).is_file(), "{f}");
            assert!(md.contains(&format!("]({f})")), "{f} not linked");
        }
    }
    assert_eq!(s.variants.len(), variants().len());
    for v in &s.variants {
        assert!(
            md.contains(&format!("| {} |", v.variant.id))
                || md.contains(&format!("| +{} |", v.variant.id))
        );
        assert_eq!(v.findings.len(), FINDINGS.len());
        assert!(
            v.distance.is_finite() && v.k_trend.is_finite(),
            "{}",
            v.variant.id
        );
        assert!(out
            .join(format!(
                "variants/{}/table2/sweep/episodes.csv",
                v.variant.id
            ))
            .is_file());
    }
    // The defaults' row is today's model: the same Table 2 numbers as the
    // reproduction's quick run of the same seed would give, and the choices
    // that change the physics change the numbers.
    let d = &s.variants[0];
    assert!(d.changed.is_empty());
    let wide = s
        .variants
        .iter()
        .find(|v| v.variant.id == "v_wide")
        .unwrap();
    assert_ne!(wide.table2.baseline.median, 0.0);
    assert_ne!(wide.table2.per_k, d.table2.per_k);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sensitivity.json")).unwrap())
            .unwrap();
    assert_eq!(json["variants"].as_array().unwrap().len(), variants().len());

    // A broken section is caught.
    let broken = md.replacen("| defaults |", "| defaults | NaN |", 1);
    assert!(check_sensitivity_report(&broken).is_err());
    assert!(
        check_sensitivity_report(&md.replace("## How much our choices matter", "## Other"))
            .is_err()
    );
}
