//! `tclrl fmu validate`: the static checks of fmi2's `validate_fmu` (the
//! FMU's code is not loaded), and with `--run` its smoke test.

use std::path::Path;

use anyhow::{bail, Context, Result};

pub fn run(fmu: &Path, smoke: bool, steps: u64) -> Result<()> {
    let problems =
        fmi2::validate_fmu(fmu).with_context(|| format!("validating {}", fmu.display()))?;
    for p in &problems {
        println!("{}", crate::fmu_warnings::located(fmu, p));
    }
    if problems.is_empty() {
        println!(
            "{}: no problem found (static checks; the FMU's code was not loaded)",
            fmu.display()
        );
    }
    let mut failed = !problems.is_empty();
    if smoke {
        println!("smoke test (loads and runs the FMU's code):");
        let report =
            fmi2::smoke_test(fmu, steps).with_context(|| format!("loading {}", fmu.display()))?;
        for call in &report.calls {
            println!("  {call}");
        }
        match &report.failure {
            None => println!("smoke test passed"),
            Some(why) => {
                println!("smoke test failed: {why}");
                failed = true;
            }
        }
    }
    if failed {
        let n = problems.len();
        bail!(
            "{}: {n} problem{} found{}",
            fmu.display(),
            if n == 1 { "" } else { "s" },
            if smoke {
                " (see the smoke test above)"
            } else {
                ""
            }
        );
    }
    Ok(())
}
