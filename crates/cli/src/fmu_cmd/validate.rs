//! `tclrl fmu validate`: the static checks of fmi2's `validate_fmu` (the
//! FMU's code is not loaded), and with `--run` its smoke test, in a worker
//! process unless the FMU is tclrl's own or `--in-process` says otherwise
//! (the policy of `fmu simulate`, see `crate::isolation`).

use std::path::Path;

use anyhow::{bail, Context, Result};

use crate::isolation::IsolationArgs;

pub fn run(fmu: &Path, smoke: bool, steps: u64, isolation: &IsolationArgs) -> Result<()> {
    if !smoke && isolation.given() {
        bail!("--isolate, --in-process and --step-timeout apply to the smoke test: add --run");
    }
    let problems =
        fmi2::validate_fmu(fmu).with_context(|| format!("validating {}", fmu.display()))?;
    for p in &problems {
        println!("{}", env_model::warnings::located(fmu, p));
    }
    if problems.is_empty() {
        println!(
            "{}: no problem found (static checks; the FMU's code was not loaded)",
            fmu.display()
        );
    }
    let mut failed = !problems.is_empty();
    if smoke {
        match smoke_test(fmu, steps, isolation)? {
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

/// Run the smoke test, printing each call as it is made; its failure, if
/// any (a call's error status, or the worker's death).
fn smoke_test(fmu: &Path, steps: u64, isolation: &IsolationArgs) -> Result<Option<String>> {
    let archive =
        fmi2::FmuArchive::read(fmu).with_context(|| format!("loading {}", fmu.display()))?;
    let md = archive.model_description();
    let print_call = |line: &str| println!("  {line}");
    match isolation.decide(md)? {
        None => {
            println!("smoke test (loads and runs the FMU's code in this process):");
            let fmu = crate::cache::open_fmu(fmu)?;
            let options = fmi2::InstanceOptions {
                call_logger: Some(Box::new(print_call)),
                ..fmi2::InstanceOptions::default()
            };
            Ok(fmi2::smoke_test_fmu(&fmu, steps, options).failure)
        }
        Some(iso) => {
            println!("smoke test (loads and runs the FMU's code in a worker process):");
            let mut on_call = print_call;
            match fmu_worker::smoke_test_isolated(fmu, &md.model_name, steps, &mut on_call, &iso) {
                Ok(report) => Ok(report.failure),
                Err(e @ fmu_worker::WorkerError::Simulation(_)) => {
                    Err(e).with_context(|| format!("loading {}", fmu.display()))
                }
                Err(e) => Ok(Some(error_text::chain(&e))),
            }
        }
    }
}
