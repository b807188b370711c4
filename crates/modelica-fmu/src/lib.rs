//! Modelica -> FMI 2.0 FMU exporter (Co-Simulation and Model Exchange), with
//! rumoca 0.7.28 as the front end.
//!
//! # Pipeline
//!
//! 1. **Parse** the `.mo` text with rumoca.
//! 2. **Expand arrays of components** of the exported class (module
//!    `arrays`): `TCL tcl[n](C = {...}, each theta_a = 32)` becomes the
//!    scalar components `tcl[1]` ... `tcl[n]` with literal modifiers,
//!    `for` equations are unrolled, `tcl[i].v` names element i and
//!    `sum(tcl.P)` becomes an n-ary sum; the structural parameter `n` is
//!    fixed (its binding or [`load_model_with`]'s value) and removed.
//! 3. **Check the parsed AST** (module `ast_checks`) for constructs rumoca 0.7.28
//!    flattens *silently wrong*, walking the instance tree of the exported
//!    class: arrays of components, `for` and `sum` inside component
//!    classes, binding modifiers on component inputs
//!    (`TCL t(v = v)`), modifiers on other non-parameter members, nested
//!    modifiers (`t(theta(start = 1))`), modifiers on `extends`, and
//!    classes that inherit from themselves (`model Rec extends Rec;`,
//!    which rumoca accepts; checked first). These are rejected with the
//!    file and line.
//! 4. **Flatten** with rumoca (`Compiler::compile_parsed_ref`) and take its
//!    flattened class: prefixed scalar names (`tcl[7].theta`), equations as
//!    written with their source locations. Literal parameter modifiers found
//!    in step 3 are checked to have survived (`tcl[7].C == 3.3714`). Above
//!    256 array elements, rumoca (quadratic in the number of components)
//!    flattens the first element of each array only and the exporter
//!    replicates it (module `flatten`; tested to give the same IR).
//! 5. **Lower** (module `lower`) to IR variables and equations. The variable
//!    classification is ours, not rumoca's DAE: states are the arguments of
//!    `der()`, discrete variables are those assigned in `when` equations
//!    (rumoca files Boolean discretes among the algebraic variables),
//!    top-level inputs are inputs, inputs of sub-components are algebraic
//!    (defined by equations such as `tcl[1].v = v`), outputs are the top-level
//!    `output`s. Only a small, explicit subset of Modelica is accepted
//!    (arithmetic, `^`, relations, `and/or/not`, `if` expressions, `min`,
//!    `max`, `abs`, `sqrt`, `exp`, `log`, `sin`, `cos`, `time`, `pre`,
//!    `der(x)` (times a coefficient) on one side of an equation, `when` /
//!    `elsewhen` with assignments); anything else is an error naming the
//!    construct and line.
//! 6. **Causalise** (module `causalise`): every state has one derivative equation
//!    (`a*der(x) = e` becomes `der(x) = e / a`), every discrete variable is
//!    assigned by one `when` equation, every algebraic unknown is matched to
//!    exactly one equation that has it alone on one side; the assignments
//!    are sorted topologically and algebraic loops are reported, not solved.
//! 7. **Generate** the FMU with [`fmu_codegen::build_fmu`].
//!
//! rumoca's own DAE is not used for equations: its BLT pass rewrites them
//! and its `when` translation turns each `elsewhen` branch into an
//! independent condition, dropping the branch priority.
//!
//! The exporter never emits an FMU it is not sure about: every construct
//! outside the subset, every count mismatch and every suspected rumoca
//! mis-flattening is an [`ExportError`].
//!
//! # rumoca 0.7.28 quirks worked around
//!
//! Observed on this version (the tests in `tests/rejections.rs` pin them):
//!
//! * `Child a[2](k = {1, 2})` flattens to *one* `a.k`, `a.x`, ...; the
//!   equations `a[1].v = 1; a[2].v = 2;` both become `a.v = ...` and the array
//!   modifier turns into an initial equation. Expanded before flattening in
//!   the exported class (step 2), rejected inside component classes.
//! * Flattening costs time quadratic in the number of components (3.5 s for
//!   2,000 TCLs, about 90 s for 10,000); large arrays are replicated by the
//!   exporter instead (step 4).
//! * `Child b(v = 3)` with `v` an input of `Child` becomes `start = 3` of
//!   `b.v`; the equation is lost. Rejected; write `b.v = 3;`.
//! * `Child b(x(start = 4))` vanishes from the parsed AST (the start value
//!   stays the class default), and `extends A(k = 5)` keeps `k` at `A`'s
//!   default. Both rejected (the nested modifier is found in the source text).
//! * Every `Real`/`Integer` declaration without a value gets a synthetic
//!   start `0.0`/`0` stored exactly like a binding `= 0.0`; only the missing
//!   source location tells them apart (`Real w;` is not `Real w = 0.0;`).
//! * A `Boolean` assigned in a `when` but not declared `discrete` lands among
//!   the algebraic variables of the DAE; we classify by the `when`
//!   assignment instead.
//! * The DAE's equations are reordered and rewritten (`T_v*der(v) = v_set - v`
//!   comes out as `der(v) = (v_set - v)/T_v`, which its pretty printer shows
//!   without the parentheses), and `when a then on = true; elsewhen b then
//!   on = false;` becomes two independent reset statements. We use the
//!   flattened class instead and only cross-check the set of states against
//!   the DAE.
//! * Flattening keeps the literal values of parameter modifiers on scalar
//!   components (`tcl[7].C = 3.3714`); this is verified on every export.
//! * Syntax errors come with ANSI colours whatever the output (owo-colors
//!   in rumoca's diagnostic); escape sequences are removed from every
//!   message of rumoca's that goes into an [`ExportError`].

mod arrays;
mod ast_checks;
mod causalise;
mod consteval;
mod error;
mod flatten;
mod lower;

use std::path::{Path, PathBuf};

use fmu_codegen::ir::{Experiment, Model, VarKind};
use rumoca::ir::ast::{Expression, OpBinary};

pub use arrays::{StructuralParameters, MAX_ARRAY_SIZE};
pub use error::{ExportError, SourceRef};

/// What [`export`] produced.
#[derive(Debug)]
pub struct ExportReport {
    /// Where the FMU was written.
    pub fmu_path: PathBuf,
    /// Full Modelica class name (`TCLGrid.Feeder`).
    pub class_name: String,
    pub states: usize,
    pub discretes: usize,
    pub parameters: usize,
    pub inputs: usize,
    pub outputs: usize,
    /// The back end's report.
    pub build: fmu_codegen::BuildReport,
}

/// Parses, flattens, checks and causalises `class` from the Modelica text
/// `source`, with the structural parameters at their defaults. `file_name`
/// is used in messages (`TCLGrid.mo:42: ...`).
pub fn load_model(source: &str, file_name: &str, class: &str) -> Result<Model, ExportError> {
    load_model_with(source, file_name, class, &StructuralParameters::new())
}

/// [`load_model`] with structural parameters set (`n` -> 200): the sizes of
/// arrays of components and `for` ranges are fixed at export.
pub fn load_model_with(
    source: &str,
    file_name: &str,
    class: &str,
    structural: &StructuralParameters,
) -> Result<Model, ExportError> {
    load(
        source,
        file_name,
        class,
        structural,
        flatten::Strategy::Auto,
    )
}

pub(crate) fn load(
    source: &str,
    file_name: &str,
    class: &str,
    structural: &StructuralParameters,
    strategy: flatten::Strategy,
) -> Result<Model, ExportError> {
    let class_path: Vec<&str> = class.split('.').collect();
    let identifier = class_path.last().copied().unwrap_or_default().to_string();
    if !is_c_identifier(&identifier) {
        return Err(ExportError::BadIdentifier {
            path: file_name.to_string(),
            identifier,
        });
    }

    let mut def = guarded(file_name, class, || {
        rumoca::parse_source(source, file_name).map_err(|e| ExportError::Syntax {
            file: file_name.to_string(),
            message: error::plain_text(&e.to_string()),
        })
    })?;
    let Some(class_def) = ast_checks::find_class(&def, &class_path) else {
        return Err(ExportError::ClassNotFound {
            class: class.to_string(),
            file: file_name.to_string(),
            available: ast_checks::model_names(&def),
        });
    };
    ast_checks::check_extends_cycles(&def, &class_path, file_name)?;
    let description = class_def
        .description
        .iter()
        .map(|t| t.text.as_str())
        .collect::<Vec<_>>()
        .join("");
    let experiment = experiment(
        &class_def.annotation,
        file_name,
        class_def.name.location.start_line,
    )?;
    let expansion = arrays::expand(&mut def, &class_path, source, file_name, structural)?;
    let flat = flatten::flatten(&def, &expansion, &class_path, source, file_name, strategy)?;

    let lowered = lower::lower(&flat.class, file_name)?;
    cross_check_states(&flat.dae_states, &lowered.variables, file_name)?;
    let variables = lowered.variables.clone();
    let causal = causalise::causalise(lowered, file_name)?;
    let parameters: String = expansion
        .structural
        .iter()
        .map(|(n, v)| format!("{n}={v}\n"))
        .collect();
    Ok(Model {
        identifier,
        class_name: class.to_string(),
        description,
        variables,
        assignments: causal.assignments,
        derivatives: causal.derivatives,
        whens: causal.whens,
        experiment,
        guid_seed: format!("{class}\n{parameters}{source}"),
    })
}

/// Reads `mo_path`, loads `class` ([`load_model`]) and writes the FMU to `out`.
pub fn export(
    mo_path: &Path,
    class: &str,
    out: &Path,
    options: &fmu_codegen::BuildOptions,
) -> Result<ExportReport, ExportError> {
    export_with(mo_path, class, &StructuralParameters::new(), out, options)
}

/// [`export`] with structural parameters set ([`load_model_with`]).
pub fn export_with(
    mo_path: &Path,
    class: &str,
    structural: &StructuralParameters,
    out: &Path,
    options: &fmu_codegen::BuildOptions,
) -> Result<ExportReport, ExportError> {
    // The FMU never replaces its own source (`export M.mo -o M.mo`, or a
    // link from the output to the source).
    infile::check_outputs(&[("the Modelica source", mo_path)], &[("the FMU", out)])?;
    let source = infile::read_to_string(mo_path, infile::MODELICA_SOURCE)?;
    let model = load_model_with(&source, &mo_path.display().to_string(), class, structural)?;
    let build = fmu_codegen::build_fmu(&model, out, options)?;
    let count = |k: VarKind| model.variables.iter().filter(|v| v.kind == k).count();
    Ok(ExportReport {
        fmu_path: out.to_path_buf(),
        class_name: class.to_string(),
        states: count(VarKind::State),
        discretes: count(VarKind::Discrete),
        parameters: count(VarKind::Parameter),
        inputs: count(VarKind::Input),
        outputs: model.variables.iter().filter(|v| v.is_output).count(),
        build,
    })
}

/// `fmus/<last segment of the class name>.fmu`, e.g. `fmus/Feeder.fmu`.
pub fn default_output_path(class: &str) -> PathBuf {
    default_output_path_with(class, &StructuralParameters::new())
}

/// Like [`default_output_path`], with the structural parameters set at
/// export in the name (`fmus/Feeder_n200.fmu`), so that a feeder of another
/// size never replaces the default `fmus/Feeder.fmu` the experiments use.
pub fn default_output_path_with(class: &str, structural: &StructuralParameters) -> PathBuf {
    let name = class.rsplit('.').next().unwrap_or(class);
    let suffix: String = structural.iter().map(|(n, v)| format!("_{n}{v}")).collect();
    Path::new("fmus").join(format!("{name}{suffix}.fmu"))
}

fn is_c_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Runs a rumoca call, turning a panic inside rumoca into an error (user
/// input must never crash the exporter).
pub(crate) fn guarded<T>(
    file: &str,
    class: &str,
    f: impl FnOnce() -> Result<T, ExportError>,
) -> Result<T, ExportError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|panic| {
        let message = panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "unknown panic".to_string());
        Err(ExportError::Flatten {
            file: file.to_string(),
            class: class.to_string(),
            message: format!("rumoca panicked: {}", error::plain_text(&message)),
        })
    })
}

/// Our state classification must agree with rumoca's DAE (`x`); a mismatch
/// means we and rumoca read the model differently, so refuse rather than guess.
fn cross_check_states(
    dae_states: &std::collections::BTreeSet<String>,
    variables: &[fmu_codegen::ir::Variable],
    file: &str,
) -> Result<(), ExportError> {
    let rumoca_states: std::collections::BTreeSet<&str> =
        dae_states.iter().map(String::as_str).collect();
    let our_states: std::collections::BTreeSet<&str> = variables
        .iter()
        .filter(|v| v.kind == VarKind::State)
        .map(|v| v.name.as_str())
        .collect();
    if rumoca_states != our_states {
        let differ: Vec<&str> = rumoca_states
            .symmetric_difference(&our_states)
            .copied()
            .collect();
        return Err(ExportError::Unsupported {
            at: SourceRef::new(file, 0),
            what: format!(
                "rumoca's DAE and the exporter disagree on which variables are states ({}); \
                 refusing to build a possibly wrong FMU",
                differ.join(", ")
            ),
        });
    }
    Ok(())
}

/// `annotation(experiment(StartTime = ..., StopTime = ..., Tolerance = ...,
/// Interval = ...))` on the exported class. Modelica's defaults: 0 and 1 s.
fn experiment(annotation: &[Expression], file: &str, line: u32) -> Result<Experiment, ExportError> {
    let mut exp = Experiment {
        start_time: 0.0,
        stop_time: 1.0,
        tolerance: None,
        step_size: None,
    };
    for entry in annotation {
        let Expression::FunctionCall { comp, args } = entry else {
            continue;
        };
        if comp.to_string() != "experiment" {
            continue;
        }
        for arg in args {
            let Expression::Binary {
                op: OpBinary::Assign(_),
                lhs,
                rhs,
            } = arg
            else {
                continue;
            };
            let key = lhs.to_string();
            let value = match ast_checks::literal(rhs) {
                Some(ast_checks::Literal::Number(x)) => x,
                _ => {
                    return Err(ExportError::Unsupported {
                        at: SourceRef::new(
                            file,
                            rhs.get_location().map(|l| l.start_line).unwrap_or(line),
                        ),
                        what: format!("experiment annotation `{key} = {rhs}`: expected a number"),
                    })
                }
            };
            match key.as_str() {
                "StartTime" => exp.start_time = value,
                "StopTime" => exp.stop_time = value,
                "Tolerance" => exp.tolerance = Some(value),
                "Interval" => exp.step_size = Some(value),
                _ => {}
            }
        }
    }
    if exp.stop_time < exp.start_time {
        return Err(ExportError::Unsupported {
            at: SourceRef::new(file, line),
            what: format!(
                "experiment annotation: StopTime {} is before StartTime {}",
                exp.stop_time, exp.start_time
            ),
        });
    }
    Ok(exp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_output_path_uses_last_segment_of_class_name() {
        assert_eq!(
            default_output_path("TCLGrid.Feeder"),
            Path::new("fmus/Feeder.fmu")
        );
        assert_eq!(default_output_path("Decay"), Path::new("fmus/Decay.fmu"));
    }

    #[test]
    fn default_output_path_names_structural_parameters() {
        let p = StructuralParameters::from([("n".to_string(), 200)]);
        assert_eq!(
            default_output_path_with("TCLGrid.Feeder", &p),
            Path::new("fmus/Feeder_n200.fmu")
        );
    }

    #[test]
    fn c_identifier_check_rejects_quoted_modelica_names() {
        assert!(is_c_identifier("Feeder"));
        assert!(is_c_identifier("_x1"));
        assert!(!is_c_identifier("1x"));
        assert!(!is_c_identifier("'my model'"));
    }
}
