//! Checking the feeder's environment file against the models' variables:
//! re-drawing `u` needs it tunable (the native feeder's is, the toy's not).

use agent::check::check;
use agent::mock::ToySim;
use agent::Binning;
use feeder::EnvConfig;
use simulator::Simulator;
use tcl_model::NativeFeeder;

#[test]
fn resample_problems_name_the_key_and_the_reason() {
    let mut spec = EnvConfig {
        u_redraw_every: Some(10.0),
        ..EnvConfig::default()
    }
    .to_spec(0, &Binning::default())
    .unwrap();
    let native = NativeFeeder::new(20);
    assert!(check(&spec, native.variables()).is_empty());
    // the toy model's u is a fixed parameter (the FMU's is tunable)
    let toy = ToySim::default();
    let p = check(&spec, toy.variables());
    assert!(
        p.iter().any(|p| p.key == "resample.\"tcl*.u\""
            && p.message.contains("cannot be changed during a run")),
        "{p:?}"
    );
    spec.resample.insert("tcl*.u".into(), 2.5);
    spec.resample.insert("P_ref_height".into(), 1.0);
    let p: Vec<String> = check(&spec, native.variables())
        .iter()
        .map(|p| p.to_string())
        .collect();
    assert!(
        p.iter().any(|m| m.contains("whole number of time.step")),
        "{p:?}"
    );
    assert!(
        p.iter().any(|m| m.contains("not a key of [randomize]")),
        "{p:?}"
    );
}
