//! Compilation of the generated sources and the deterministic `.fmu` archive.

use std::io::Write as _;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use zip::write::SimpleFileOptions;

use crate::{generate_with_options, ir, BuildOptions, BuildReport, CodegenError, GeneratedSources};

/// Flags besides the optimisation level; fixed so builds are reproducible.
const CFLAGS: [&str; 6] = [
    "-std=c99",
    "-fPIC",
    "-shared",
    "-fvisibility=hidden",
    "-ffp-contract=off",
    "-fno-ident",
];

/// Generate, compile and package `model` into the FMU file `out`
/// (written atomically: a temporary file in the same directory, renamed).
pub fn build_fmu(
    model: &ir::Model,
    out: &Path,
    options: &BuildOptions,
) -> Result<BuildReport, CodegenError> {
    let gen = generate_with_options(model, options)?;
    let scratch = tempfile::tempdir().map_err(|e| CodegenError::io(Path::new("<tempdir>"), e))?;
    for f in &gen.files {
        let p = scratch.path().join(&f.name);
        std::fs::write(&p, &f.contents).map_err(|e| CodegenError::io(&p, e))?;
    }
    let so_name = format!("{}.so", gen.model_identifier);
    let started = Instant::now();
    compile(scratch.path(), &so_name, options)?;
    let compile_seconds = started.elapsed().as_secs_f64();
    let so_path = scratch.path().join(&so_name);
    let so = std::fs::read(&so_path).map_err(|e| CodegenError::io(&so_path, e))?;

    let archive = zip_fmu(&gen, &so_name, &so, options.fixed_timestamp)?;
    write_atomically(out, &archive)?;
    Ok(BuildReport {
        guid: gen.guid,
        model_identifier: gen.model_identifier,
        n_states: gen.n_states,
        n_event_indicators: gen.n_event_indicators,
        n_variables: gen.n_variables,
        compile_seconds,
    })
}

fn compiler_command(options: &BuildOptions) -> Vec<String> {
    let cc = options
        .cc
        .clone()
        .or_else(|| std::env::var("CC").ok().filter(|s| !s.trim().is_empty()))
        .unwrap_or_else(|| "cc".to_string());
    cc.split_whitespace().map(str::to_string).collect()
}

fn compile(dir: &Path, so_name: &str, options: &BuildOptions) -> Result<(), CodegenError> {
    let cc = compiler_command(options);
    let shown = cc.join(" ");
    let (program, pre_args) = cc
        .split_first()
        .ok_or_else(|| CodegenError::CompilerNotFound {
            compiler: shown.clone(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "empty compiler command"),
        })?;
    let output = Command::new(program)
        .args(pre_args)
        .args(CFLAGS)
        .arg(&options.opt_level)
        .arg("-o")
        .arg(so_name)
        .args(crate::xml::SOURCE_FILES)
        .arg("-lm")
        .current_dir(dir)
        .env("LC_ALL", "C")
        .output()
        .map_err(|source| CodegenError::CompilerNotFound {
            compiler: shown.clone(),
            source,
        })?;
    if !output.status.success() {
        return Err(CodegenError::CompileFailed {
            compiler: shown,
            stderr: String::from_utf8_lossy(&output.stderr).into_owned(),
        });
    }
    Ok(())
}

fn zip_fmu(
    gen: &GeneratedSources,
    so_name: &str,
    so: &[u8],
    fixed_timestamp: bool,
) -> Result<Vec<u8>, CodegenError> {
    let stamp = if fixed_timestamp {
        zip::DateTime::default()
    } else {
        now_utc()
    };
    let options = SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .last_modified_time(stamp)
        .unix_permissions(0o644);
    let mut entries: Vec<(String, &[u8])> = vec![
        (format!("binaries/linux64/{so_name}"), so),
        (
            "modelDescription.xml".to_string(),
            gen.model_description.as_bytes(),
        ),
    ];
    for f in &gen.files {
        entries.push((format!("sources/{}", f.name), f.contents.as_bytes()));
    }
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    for (name, data) in entries {
        w.start_file(name.as_str(), options)?;
        w.write_all(data)
            .map_err(|e| CodegenError::io(Path::new(&name), e))?;
    }
    Ok(w.finish()?.into_inner())
}

fn write_atomically(out: &Path, bytes: &[u8]) -> Result<(), CodegenError> {
    // `-o new/dir/x.fmu` and a fresh clone's `fmus/` both just work: the
    // parent is created; a special file as `-o` is refused, not replaced.
    outfile::write_atomic(out, bytes).map_err(CodegenError::Output)
}

/// Current UTC time as a zip time stamp (clamped to the zip range).
fn now_utc() -> zip::DateTime {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    zip::DateTime::from_date_and_time(
        year.clamp(1980, 2107) as u16,
        month as u8,
        day as u8,
        (rem / 3600) as u8,
        (rem % 3600 / 60) as u8,
        (rem % 60) as u8,
    )
    .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn current_time_converts_to_a_valid_zip_date() {
        let d = now_utc();
        assert!(d.year() >= 2024);
        assert!((1..=12).contains(&d.month()));
    }
}
