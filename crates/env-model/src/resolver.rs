//! [`ModelResolver`]: how every front end (the CLI, the Python module)
//! turns an environment file, `--backend` or `--fmu` into a [`Model`]:
//! where exports are cached and with which key, whether an FMU is
//! isolated, where the feeder's FMU comes from.

use std::path::{Path, PathBuf};

use agent::EnvSpec;
use modelica_fmu::StructuralParameters;

use crate::checkout::checkout_feeder_fmu;
use crate::export::{cached_export, embedded_feeder_fmu, ExporterIdentity};
use crate::isolation::IsolationPolicy;
use crate::{cache, warnings, Model, ModelError, BUILT_IN, NATIVE_FEEDER_TCLS};

/// Which feeder model `--backend` (or the Python `backend=`) asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Native,
    Fmu,
}

/// Resolves models with one policy: the user cache, the exporter's
/// identity in every export key, the isolation policy and the project
/// whose `fmus/Feeder.fmu` is the feeder's FMU.
#[derive(Debug, Clone)]
pub struct ModelResolver {
    /// The user cache (see [`crate::cache`]): exports and unpacked FMUs.
    pub cache: PathBuf,
    /// Part of every export key: another exporter exports again.
    pub exporter: ExporterIdentity,
    pub isolation: IsolationPolicy,
    /// The checkout whose `fmus/Feeder.fmu` the feeder runs on (see
    /// [`crate::checkout`]); `None`: the feeder source built into the
    /// binary, exported into the cache.
    pub project: Option<PathBuf>,
    /// No notes on stderr (exports, an FMU's warnings).
    pub quiet: bool,
}

/// An environment file to resolve, besides its content.
#[derive(Debug, Clone, Copy)]
pub struct EnvRequest<'a> {
    /// Names the file in messages (its path, or `<dict>`).
    pub label: &'a str,
    /// Relative `fmu` and `modelica.file` paths start here.
    pub base_dir: &'a Path,
    /// Use this FMU whatever the file names (`--fmu`).
    pub fmu_override: Option<&'a Path>,
    /// `--backend`: the feeder's FMU for `simulator = "native-feeder"`.
    pub backend: Option<Backend>,
}

/// The directory holding an environment file (relative paths in it start there).
pub fn base_dir(env_path: &Path) -> PathBuf {
    env_path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

impl ModelResolver {
    /// The user cache of [`cache::cache_dir`], this build's exporter, no
    /// project, notes on stderr.
    pub fn new(isolation: IsolationPolicy) -> Self {
        ModelResolver {
            cache: cache::cache_dir(),
            exporter: ExporterIdentity::of_this_build(),
            isolation,
            project: None,
            quiet: false,
        }
    }

    /// Where FMUs are unpacked.
    pub fn unpack_dir(&self) -> PathBuf {
        cache::unpack_dir(&self.cache)
    }

    /// How FMUs are opened in this process: through the unpack cache.
    pub fn open_options(&self) -> fmi2::OpenOptions {
        fmi2::OpenOptions {
            unpack_cache: Some(self.unpack_dir()),
            ..fmi2::OpenOptions::default()
        }
    }

    /// Unpacks (or verifies, and repairs) the cache entry of the FMU at
    /// `path` in this process before isolated workers use it: a damaged
    /// entry is then reported here, where the log goes to stderr (a
    /// worker's goes nowhere).
    pub fn prepare_for_workers(&self, path: &Path) -> Result<(), fmi2::Fmi2Error> {
        fmi2::unpack_cache::prepare(path, &self.unpack_dir(), &self.open_options()).map(drop)
    }

    /// The FMU at `path` through `interface`: in worker processes when the
    /// isolation policy says so (its model description read from the
    /// archive, nothing of its code loaded here; its cache entry unpacked
    /// or repaired here, where a damaged one is reported), else opened
    /// here through the unpack cache. Its warnings are summarised in one
    /// line unless `quiet`.
    pub fn open_fmu(
        &self,
        path: &Path,
        interface: Option<agent::FmuInterface>,
    ) -> Result<Model, ModelError> {
        let open_err = |source| ModelError::Open {
            path: path.to_path_buf(),
            source: Box::new(source),
        };
        let archive = fmi2::FmuArchive::read(path).map_err(open_err)?;
        warnings::summarise(path, archive.warnings(), self.quiet);
        let md = archive.model_description().clone();
        match self.isolation.decide(&md, &self.unpack_dir())? {
            Some(isolation) => {
                self.prepare_for_workers(path).map_err(open_err)?;
                Model::isolated_fmu(path, md, interface, isolation)
            }
            None => {
                let fmu = fmi2::Fmu::open_with(path, &self.open_options()).map_err(open_err)?;
                Model::from_fmu(fmu, path, interface)
            }
        }
    }

    /// The FMU of `class` in `source` with `structural` fixed, from the
    /// cache or exported into it.
    pub fn export(
        &self,
        source: &Path,
        class: &str,
        structural: &StructuralParameters,
    ) -> Result<PathBuf, ModelError> {
        cached_export(
            &self.cache,
            source,
            class,
            structural,
            &self.exporter,
            self.quiet,
        )
    }

    /// The feeder's FMU of `tcls` TCLs (None: the source's 20) exported
    /// from the source built into the binary into the cache.
    pub fn embedded_feeder_fmu(&self, tcls: Option<usize>) -> Result<PathBuf, ModelError> {
        embedded_feeder_fmu(&self.cache, tcls, &self.exporter, self.quiet)
    }

    /// The feeder's FMU: the project's `fmus/Feeder.fmu` (exported again
    /// when its key changed), else [`Self::embedded_feeder_fmu`].
    pub fn feeder_fmu(&self) -> Result<PathBuf, ModelError> {
        match &self.project {
            Some(root) => checkout_feeder_fmu(root, &self.exporter, self.quiet),
            None => self.embedded_feeder_fmu(None),
        }
    }

    /// The feeder on `backend`: the native model of `tcls` TCLs, or the FMU
    /// at `fmu` (default [`Self::feeder_fmu`]).
    pub fn feeder(
        &self,
        backend: Backend,
        fmu: Option<&Path>,
        tcls: usize,
    ) -> Result<Model, ModelError> {
        match backend {
            Backend::Native => Ok(Model::Native { tcls }),
            Backend::Fmu => {
                let path = match fmu {
                    Some(p) => p.to_path_buf(),
                    None => self.feeder_fmu()?,
                };
                self.open_fmu(&path, None)
            }
        }
    }

    /// The model of `spec`: the override FMU first, then the feeder's FMU
    /// for the feeder's file under `Backend::Fmu`, then the file's `fmu`,
    /// `modelica` or `simulator`.
    pub fn resolve(&self, spec: &EnvSpec, how: &EnvRequest) -> Result<Model, ModelError> {
        let interface = spec.interface;
        if let Some(p) = how.fmu_override {
            return self.open_fmu(p, interface);
        }
        let env = how.label.to_string();
        let native_feeder = spec.simulator.as_deref() == Some("native-feeder");
        match how.backend {
            Some(Backend::Fmu) if native_feeder => {
                return self.open_fmu(&self.feeder_fmu()?, interface)
            }
            Some(Backend::Native) if !native_feeder => {
                return Err(ModelError::NativeNeedsNativeFeeder { env })
            }
            _ => {}
        }
        let sources = [
            spec.fmu.is_some(),
            spec.modelica.is_some(),
            spec.simulator.is_some(),
        ];
        if sources.iter().filter(|&&s| s).count() > 1 {
            return Err(ModelError::SeveralModels { env });
        }
        if let Some(fmu) = &spec.fmu {
            return self.open_fmu(&how.base_dir.join(fmu), interface);
        }
        if let Some(m) = &spec.modelica {
            let path = self.export(
                &how.base_dir.join(&m.file),
                &m.model,
                &StructuralParameters::new(),
            )?;
            return self.open_fmu(&path, interface);
        }
        if interface.is_some() {
            return Err(ModelError::InterfaceOfBuiltIn { env });
        }
        match spec.simulator.as_deref() {
            Some("native-feeder") => Ok(Model::Native {
                tcls: NATIVE_FEEDER_TCLS,
            }),
            Some(other) => Err(ModelError::NotBuiltIn {
                env,
                name: other.to_string(),
                hint: did_you_mean::hint(other, BUILT_IN),
                built_in: BUILT_IN.join(", "),
            }),
            None => Err(ModelError::NoModel { env }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(model: &str) -> EnvSpec {
        EnvSpec::from_toml(&format!(
            "{model}\n[time]\nstep = 1.0\nsteps = 2\n[[action]]\nvariable = \"k_in\"\nvalues = [0.0]\n[episode]\nreward = \"1\"\n"
        ))
        .unwrap()
    }

    /// A resolver on the cache at `cache`, exporter `exporter`, in process.
    fn resolver(cache: &Path, exporter: &str) -> ModelResolver {
        ModelResolver {
            cache: cache.to_path_buf(),
            exporter: ExporterIdentity::new(exporter),
            isolation: IsolationPolicy::in_process(),
            project: None,
            quiet: true,
        }
    }

    fn request(backend: Option<Backend>) -> EnvRequest<'static> {
        EnvRequest {
            label: "env.toml",
            base_dir: Path::new("."),
            fmu_override: None,
            backend,
        }
    }

    #[test]
    fn the_native_feeder_is_built_in_and_other_names_get_a_suggestion() {
        let r = resolver(Path::new("/nonexistent"), "a");
        let m = r
            .resolve(&spec("simulator = \"native-feeder\""), &request(None))
            .unwrap();
        assert!(matches!(m, Model::Native { tcls: 20 }));
        assert!(m.variables().find("P_total").is_some());
        let e = r
            .resolve(&spec("simulator = \"native-feder\""), &request(None))
            .err()
            .unwrap();
        let text = e.to_string();
        assert!(
            text.starts_with("env.toml: simulator = \"native-feder\" is not a built-in model")
                && text.contains("native-feeder"),
            "{text}"
        );
    }

    #[test]
    fn a_file_must_name_exactly_one_model() {
        let r = resolver(Path::new("/nonexistent"), "a");
        let e = r.resolve(&spec(""), &request(None)).err().unwrap();
        assert!(matches!(e, ModelError::NoModel { .. }), "{e}");
        let e = r
            .resolve(
                &spec("simulator = \"native-feeder\"\nfmu = \"x.fmu\""),
                &request(None),
            )
            .err()
            .unwrap();
        assert!(matches!(e, ModelError::SeveralModels { .. }), "{e}");
    }

    #[test]
    fn backend_fmu_asks_for_the_feeder_fmu_and_reports_why_it_cannot_open() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = resolver(dir.path(), "a");
        // A project without its feeder source.
        r.project = Some(dir.path().join("no-project"));
        let e = r
            .resolve(
                &spec("simulator = \"native-feeder\""),
                &request(Some(Backend::Fmu)),
            )
            .err()
            .unwrap();
        let chain = error_text::chain(&e);
        assert!(chain.starts_with("reading "), "{chain}");
        assert!(chain.contains("modelica/TCLGrid.mo"), "{chain}");
        let e = r
            .resolve(&spec("fmu = \"x.fmu\""), &request(Some(Backend::Native)))
            .err()
            .unwrap();
        assert!(
            matches!(e, ModelError::NativeNeedsNativeFeeder { .. }),
            "{e}"
        );
    }

    #[test]
    fn another_exporter_exports_a_cached_modelica_model_again() {
        let dir = tempfile::tempdir().unwrap();
        let source = dir.path().join("Decay.mo");
        std::fs::write(
            &source,
            "model Decay\n  Real x(start = 1, fixed = true);\nequation\n  der(x) = -x;\nend Decay;\n",
        )
        .unwrap();
        let cache = dir.path().join("cache");
        let none = StructuralParameters::new();
        let a = resolver(&cache, "exporter a");
        let first = a.export(&source, "Decay", &none).unwrap();
        assert!(first.is_file());
        assert_eq!(a.export(&source, "Decay", &none).unwrap(), first);
        let b = resolver(&cache, "exporter b");
        let second = b.export(&source, "Decay", &none).unwrap();
        assert_ne!(second, first);
        assert!(second.is_file());
        // Both are tclrl's: listed, and cleaned.
        let listed: Vec<PathBuf> = cache::list(&cache)
            .unwrap()
            .into_iter()
            .map(|e| e.path)
            .collect();
        assert_eq!(listed, [first.clone(), second.clone()]);
        let report = cache::clean(&cache).unwrap();
        assert_eq!(report.exports.len(), 2);
        assert!(cache::list(&cache).unwrap().is_empty());
        assert!(!cache.join("fmus").exists());
    }
}
