//! Code generation of FMI 2.0 FMUs (Co-Simulation and Model Exchange, one
//! binary) from a causalised model.
//!
//! [`build_fmu`] turns an [`ir::Model`] into a `.fmu`: generated C for the
//! equations (`sources/model.c`), a fixed runtime with the FMI API and the
//! solver (`sources/fmu_runtime.c`, `fmu_runtime.h`, `fmu_fmi2.h`, our own
//! FMI declarations), `modelDescription.xml` and a linux64 shared library
//! compiled with the system C compiler. The sources are listed in
//! `<SourceFiles>`, so the FMU is also a source FMU (fmpy can rebuild it).
//!
//! # Solver
//!
//! Explicit Runge-Kutta Dormand-Prince 5(4) (the coefficients of Dormand &
//! Prince 1980, as in Hairer's `DOPRI5`) with local extrapolation, PI step
//! size control (β = 0.04, safety 0.9, step ratio in [0.2, 10]) and the
//! 4th-order continuous extension for dense output. The error norm is the
//! RMS of `err_i / (atol + rtol * max(|x_i|, |x_i,new|))`. Default tolerances
//! are `rtol = 1e-10`, `atol = 1e-12`; when the importer passes
//! `toleranceDefined` to `fmi2SetupExperiment` the FMU uses `rtol = tol`,
//! `atol = tol * 1e-2`. The method is explicit: its stability interval on the
//! negative real axis is about 3.3 / h, so a mode with rate λ limits the step
//! to about 3.3 / λ (0.026 s for the feeder's fastest mode, 125 1/s); the
//! error control finds that limit by itself. A communication step never
//! steps across its end point: the last step is shortened so every
//! `fmi2DoStep(t, h)` ends exactly at `t + h`.
//!
//! Measured accuracy (tests and the report of this crate): `der(x) = -0.7 x`
//! is within 2.4e-13 of `exp(-7)` at t = 10; on the 20-TCL feeder (200 s,
//! 1 s steps, k in {0.5, 2, 7, 10}) the default tolerance stays within
//! 1.1e-9 in `v` and 2.7e-9 in `P_total` of a run at `rtol = 1e-13`, and
//! for k = 0 all 445 switching times in 600 s are within 3e-11 s of their
//! closed form.
//!
//! # Events
//!
//! Every relation (`Compare`) in an assignment, a derivative or a `when`
//! condition becomes an event indicator `g = lhs - rhs`. So do the kinks of
//! `min(a, b)`, `max(a, b)` and `abs(x)` in continuous-time code (indicator
//! `a - b`, resp. `x`; the branch is frozen between events like a relation):
//! the result is the same continuous function, but the integrator never
//! steps across a kink, which its error estimate does not see reliably (on
//! the feeder's clamped `v_set` this made the difference between errors of
//! 1e-5 and 1e-9 in `v`). `numberOfEventIndicators` counts both kinds. Relations are
//! frozen between events (Modelica semantics): continuous-time code reads the
//! stored value. After every accepted step the relations are evaluated at the
//! step end; if one differs from its frozen value, the earliest change is
//! located on the dense output by the Illinois method (with a bisection at
//! least every fourth iterate) to a bracket of max(1e-13, 8 ε |t|) seconds,
//! the right end of the bracket (where the relation has changed) becomes the
//! event time (a relation that reads no algebraic variable is evaluated alone
//! during this search, from the dense output of just the states it reads, by
//! `fmu_model_relation`: the same operations, so the same bits, at O(1)
//! instead of a whole model evaluation per iterate), the step is redone from its start up to that time (so the
//! state at the event has full step accuracy, not dense-output accuracy),
//! and event iteration runs there: relations are re-evaluated,
//! when-branches fire on false → true edges of their conditions (only the
//! first such branch of a `when`/`elsewhen` chain), and this repeats until
//! nothing changes (at most 100 iterations, else `fmi2Error`). `pre(v)` is the
//! value at the start of the current iteration step, which for a branch that
//! fires once is the value before the event. The integrator then restarts.
//! Because detection compares the relation's *current* value with its frozen
//! one (not the sign of `g`), a relation that has just switched with `g ≈ 0`
//! does not chatter: it only produces a new event when it really changes
//! back. *Time events*: a relation `time >= e` or `time < e` (or mirrored,
//! `e <= time`, `e > time`) whose threshold `e` reads only literals,
//! parameters and discrete variables (`pre` values included) changes exactly
//! at `t = e`, which is known in advance (`fmu_model_time_event`): the
//! integrator ends its step exactly there instead of stepping across and
//! locating it, and the event time is `e` to the bit (a threshold within a
//! few ulp of the present time is located as below). This is how
//! `when time >= pre(t_next) then ... end when` schedules an event at a time
//! computed at an earlier event (the tap changer of `TCLGrid.TapFeeder`).
//! An event at a communication point `t + h` is handled inside that
//! `fmi2DoStep`, before it returns. Other time relations (`time > t1`, or a
//! threshold that reads a state) are located like state events, to the same
//! precision. When-branches never fire at
//! initialisation. With debug logging on for `logEvents`, every discrete
//! variable that changed at an event is logged as
//! `event at t=%.17g: <name> = <value>` (`true`/`false` for Booleans).
//! A change that cannot matter is not an
//! event: a relation read by no continuous-time equation and occurring in
//! `when` conditions only with one polarity (e.g. `when x < a then`, whose
//! relation falls again just after the event it caused) can make no condition
//! rise by changing in the other direction; such a change is taken over at
//! the end of the accepted step (with the conditions' edge memory) instead of
//! being located and restarting the integrator.
//!
//! # Model Exchange
//!
//! The same binary also implements the Model Exchange calls (the
//! `ModelExchange` element, `completedIntegratorStepNotNeeded`): the
//! importer sets time and states and reads `der(x)` from the same
//! `fmu_model_eval`, with the relations frozen between events as above.
//! Relation k's event indicator is its `g`, oriented so that it is positive
//! where the relation is true (`rel_dir`), plus a hysteresis of ±1e-12 on
//! the side of its frozen value: so `z > 0` exactly when the frozen value
//! is true, and `z = 0` is reached only once the relation has changed. An
//! importer whose root finder stops on `z = 0` to the bit (fmpy's CVode and
//! diffsol both did, on the thermostat threshold 20.25) then finds the new
//! value there instead of losing the crossing. `fmi2NewDiscreteStates`
//! runs the whole event iteration above in one call; events never change
//! the states; there are no step events, and the time events above are
//! event indicators like the others here (no `nextEventTime`).
//!
//! # Tunable parameters
//!
//! Our choice of which parameters may change between communication steps
//! (`variability="tunable"`): every Real parameter with a literal value
//! (`initial="exact"`) that no start value of a state or discrete variable
//! reads, directly or through calculated parameters. Start values are
//! consumed once, at initialisation, so the parameters they read are
//! structural and stay `fixed`, as do Integer and Boolean parameters (array
//! sizes, initial switch states). A calculated parameter that depends on a
//! tunable one is declared tunable too (it changes with it; it is never set).
//! A tunable parameter may be set before initialisation, between
//! communication steps (Co-Simulation) and in Event Mode (Model Exchange);
//! a changed value makes the FMU recompute every calculated parameter and
//! every hoisted parameter-only subexpression (`fmu_model_parameters`, the
//! statements of initialisation) and, as for a changed input, run the event
//! iteration at the start of the next step, so relations that read it (e.g.
//! `time < t_ref_step`, `theta > theta_max`) are re-evaluated there. Setting
//! the value it already has changes nothing, to the bit. For the feeder:
//! `tcl[N].u`, `R`, `C`, `g0`, `theta_a`, `theta_min`, `theta_max`, `range`,
//! `P_ref_*`, `t_ref_step`, `v_min`, `v_max` and `T_v` are tunable;
//! `tcl[N].theta_start` (start of `theta`), `tcl[N].on_start` and `n` are
//! fixed.
//!
//! # Evaluation cost
//!
//! Parameter-only subexpressions of continuous-time code (e.g. the `R*C + R*u*range`
//! of a derivative) are computed by `fmu_model_parameters` at initialisation
//! and after a tunable parameter changed, not at every right-hand side
//! evaluation, with the same operations, so the results are bit-identical. The solver writes stage states into the
//! model's variables and the model writes derivatives into the solver's
//! stage vectors directly.
//!
//! # Size
//!
//! The generated C is one statement per equation, with every run of
//! statements that repeat up to their value references and literals (the
//! equations of an array of components) rolled into a loop over the
//! repetitions (module `roll`); an [`ir::Expr::Sum`] is accumulated term by
//! term into a local, so it rolls too. Each repetition executes exactly the
//! statement it replaces, so results are bit-identical to straight-line
//! code, while `model.c` grows with the number of *distinct* equations, not
//! with the number of components: a 2,000-TCL feeder compiles in about 1 s
//! at `-O3` instead of 2.5 minutes. Relations are found through a
//! structural hash, so generation is linear in the model size.
//!
//! # Determinism
//!
//! The same model and options give a byte-identical `.fmu`: the GUID is a
//! SHA-256 of the front end's `guid_seed` and all generated text; there is no
//! generation date; the compiler runs with fixed flags on relative file names
//! in a scratch directory; zip entries are sorted by name with a fixed
//! timestamp (1980-01-01) and permissions. The output file is written to a
//! temporary file in the target directory and renamed into place.

pub mod ir;

mod analysis;
mod cgen;
mod package;
mod roll;
mod xml;

use std::path::Path;

use sha2::{Digest, Sha256};

pub use package::build_fmu;

/// Errors of code generation and packaging.
#[derive(Debug, thiserror::Error)]
pub enum CodegenError {
    #[error("invalid model: {0}")]
    InvalidModel(String),
    #[error("C compiler `{compiler}` not found or not runnable")]
    CompilerNotFound {
        compiler: String,
        #[source]
        source: std::io::Error,
    },
    #[error("compiling the generated C code with `{compiler}` failed:\n{stderr}")]
    CompileFailed { compiler: String, stderr: String },
    #[error("I/O error on {path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("writing the FMU archive failed")]
    Zip(#[from] zip::result::ZipError),
    #[error(transparent)]
    Output(outfile::OutputError),
}

impl CodegenError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        CodegenError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

/// How to compile and package the FMU.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildOptions {
    /// C compiler command; `None` means `$CC`, or `cc` if that is unset.
    pub cc: Option<String>,
    /// Optimisation flag passed to the compiler (default `-O3`).
    pub opt_level: String,
    /// `generationTool` attribute of the model description.
    pub generation_tool: String,
    /// Use 1980-01-01 00:00 as the time stamp of every zip entry (needed for
    /// byte-identical FMUs); otherwise the current UTC time.
    pub fixed_timestamp: bool,
    /// Roll repeated statements into loops (default). `false` gives
    /// straight-line code with the same results, for comparison.
    pub roll_loops: bool,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            cc: None,
            // -O3 vectorises the solver's element-wise loops (SSE2, part of
            // every x86-64); without -ffast-math that changes no result bit.
            opt_level: "-O3".to_string(),
            generation_tool: format!("tclrl fmu-codegen {}", env!("CARGO_PKG_VERSION")),
            fixed_timestamp: true,
            roll_loops: true,
        }
    }
}

/// What [`build_fmu`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildReport {
    pub guid: String,
    pub model_identifier: String,
    pub n_states: usize,
    pub n_event_indicators: usize,
    /// Number of `ScalarVariable`s, including the `der(x)` variables.
    pub n_variables: usize,
    /// Wall time of the C compiler run.
    pub compile_seconds: f64,
}

/// One file under `sources/`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceFile {
    pub name: String,
    pub contents: String,
}

/// The generated text of an FMU, before compilation.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneratedSources {
    pub guid: String,
    pub model_identifier: String,
    /// Files for `sources/`, sorted by name; those in `<SourceFiles>` are
    /// `fmu_runtime.c` and `model.c`.
    pub files: Vec<SourceFile>,
    pub model_description: String,
    pub n_states: usize,
    pub n_event_indicators: usize,
    pub n_variables: usize,
}

const FMI2_H: &str = include_str!("../c/fmu_fmi2.h");
const RUNTIME_H: &str = include_str!("../c/fmu_runtime.h");
const RUNTIME_C: &str = include_str!("../c/fmu_runtime.c");

/// Generate the C sources and the model description of `model`, with the
/// default options.
pub fn generate_sources(model: &ir::Model) -> Result<GeneratedSources, CodegenError> {
    generate_with_options(model, &BuildOptions::default())
}

/// Generate the C sources and the model description of `model` (the
/// compiler options are not used).
pub fn generate_with_options(
    model: &ir::Model,
    options: &BuildOptions,
) -> Result<GeneratedSources, CodegenError> {
    let an = analysis::analyse(model)?;
    let model_c = cgen::model_c(model, &an, options.roll_loops);
    let md = xml::model_description(model, &an, &options.generation_tool);

    let mut hasher = Sha256::new();
    for part in [
        model.guid_seed.as_str(),
        model_c.as_str(),
        md.as_str(),
        FMI2_H,
        RUNTIME_H,
        RUNTIME_C,
    ] {
        hasher.update((part.len() as u64).to_le_bytes());
        hasher.update(part.as_bytes());
    }
    let guid = format_guid(&hasher.finalize());

    let files = vec![
        SourceFile {
            name: "fmu_fmi2.h".into(),
            contents: FMI2_H.into(),
        },
        SourceFile {
            name: "fmu_runtime.c".into(),
            contents: RUNTIME_C.into(),
        },
        SourceFile {
            name: "fmu_runtime.h".into(),
            contents: RUNTIME_H.into(),
        },
        SourceFile {
            name: "model.c".into(),
            contents: model_c.replace(cgen::GUID_PLACEHOLDER, &guid),
        },
    ];
    Ok(GeneratedSources {
        model_identifier: model.identifier.clone(),
        files,
        model_description: md.replace(cgen::GUID_PLACEHOLDER, &guid),
        n_states: an.states.len(),
        n_event_indicators: an.relations.len(),
        n_variables: model.variables.len() + an.states.len(),
        guid,
    })
}

/// `{8-4-4-4-12}` hex from the first 16 bytes of a digest.
fn format_guid(d: &[u8]) -> String {
    let h: String = d[..16].iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &h[0..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..32]
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guid_has_the_braced_8_4_4_4_12_form() {
        let g = format_guid(&[0xab; 32]);
        assert_eq!(g, "{abababab-abab-abab-abab-abababababab}");
    }

    #[test]
    fn no_error_repeats_its_cause() {
        let errors = [
            CodegenError::CompilerNotFound {
                compiler: "cc".into(),
                source: std::io::Error::new(
                    std::io::ErrorKind::PermissionDenied,
                    "permission denied",
                ),
            },
            CodegenError::io(
                Path::new("m.c"),
                std::io::Error::new(std::io::ErrorKind::PermissionDenied, "permission denied"),
            ),
            CodegenError::Zip(zip::result::ZipError::FileNotFound),
        ];
        for e in &errors {
            assert_eq!(error_text::repeated_cause(e), None);
            let cause = std::error::Error::source(e).unwrap().to_string();
            assert!(error_text::chain(e).ends_with(&cause), "{e}");
        }
    }
}
