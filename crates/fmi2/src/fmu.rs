//! [`Fmu`]: an unpacked, parsed and loaded FMU, ready to instantiate.

use std::collections::HashMap;
use std::ffi::CString;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::archive::{self, OpenOptions};
use crate::error::{Fmi2Error, Phase};
use crate::ffi::{self, Capabilities, InstantiateError, RawInstance};
use crate::instance::{settable_phases, CoSimulationInstance};
use crate::logging::{CallLogger, LogSink, MessageHandler};
use crate::model_description::{CoSimulation, ModelDescription, ScalarVariable, VariableType};
use crate::unpack_cache::{self, UnpackedDir};

/// The platform folder this build loads binaries from.
pub const PLATFORM: &str = "linux64";

/// One value reference of one accessor family.
#[derive(Debug, Clone, Copy)]
pub(crate) struct VrEntry {
    pub vr: u32,
    /// Index into `model_variables` of the first variable with this vr.
    pub index: usize,
    /// Phases in which a set is allowed (union over aliases), see
    /// [`crate::instance::settable_phases`].
    pub set_mask: u8,
}

/// Sorted per-family value-reference tables: a binary search validates a
/// vr and finds its set permissions without hashing or allocation.
#[derive(Debug, Default)]
pub(crate) struct VrTables {
    pub real: Vec<VrEntry>,
    pub integer: Vec<VrEntry>,
    pub boolean: Vec<VrEntry>,
    pub string: Vec<VrEntry>,
}

impl VrTables {
    fn build(md: &ModelDescription) -> VrTables {
        let mut t = VrTables::default();
        for (index, v) in md.model_variables.iter().enumerate() {
            let entry = VrEntry {
                vr: v.value_reference,
                index,
                set_mask: settable_phases(v),
            };
            t.family_mut(v.variable_type()).push(entry);
        }
        for list in [&mut t.real, &mut t.integer, &mut t.boolean, &mut t.string] {
            // Stable sort keeps document order among aliases.
            list.sort_by_key(|e| e.vr);
            let mut merged: Vec<VrEntry> = Vec::with_capacity(list.len());
            for e in list.drain(..) {
                match merged.last_mut() {
                    Some(last) if last.vr == e.vr => last.set_mask |= e.set_mask,
                    _ => merged.push(e),
                }
            }
            *list = merged;
        }
        t
    }

    fn family_mut(&mut self, t: VariableType) -> &mut Vec<VrEntry> {
        match t.access_type() {
            VariableType::Real => &mut self.real,
            VariableType::Boolean => &mut self.boolean,
            VariableType::String => &mut self.string,
            _ => &mut self.integer,
        }
    }

    /// The table of an accessor family.
    #[inline]
    pub fn family(&self, t: VariableType) -> &[VrEntry] {
        match t.access_type() {
            VariableType::Real => &self.real,
            VariableType::Boolean => &self.boolean,
            VariableType::String => &self.string,
            _ => &self.integer,
        }
    }

    /// Finds a value reference in a family.
    #[inline]
    pub fn find(&self, t: VariableType, vr: u32) -> Option<&VrEntry> {
        let list = self.family(t);
        list.binary_search_by_key(&vr, |e| e.vr)
            .ok()
            .map(|i| &list[i])
    }
}

/// Everything instances share with the [`Fmu`]; kept alive by `Arc` so an
/// instance may outlive the `Fmu` value.
#[derive(Debug)]
pub(crate) struct FmuShared {
    pub md: ModelDescription,
    pub names: HashMap<String, usize>,
    pub tables: VrTables,
    pub platforms: Vec<String>,
    pub guid: CString,
    pub resource_uri: CString,
    pub library: Arc<ffi::Library>,
    // Declared last so it is removed (or released) after the library is
    // unloaded.
    pub dir: UnpackedDir,
}

impl FmuShared {
    pub fn co_simulation(&self) -> &CoSimulation {
        self.md
            .co_simulation
            .as_ref()
            .expect("checked in Fmu::open")
    }

    /// Looks a name up, suggesting near names when it does not exist.
    pub fn variable_index(&self, name: &str) -> Result<usize, Fmi2Error> {
        self.names
            .get(name)
            .copied()
            .ok_or_else(|| Fmi2Error::UnknownVariable {
                name: name.to_string(),
                suggestions: suggest(name, self.md.model_variables.iter().map(|v| &*v.name)),
            })
    }
}

/// Up to three existing names closest to `name` (the workspace's one
/// ranking, `did_you_mean::nearest`).
pub(crate) fn suggest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Vec<String> {
    did_you_mean::nearest(name, candidates)
}

/// Percent-encodes a path for a `file://` URI.
fn file_uri(path: &Path) -> String {
    let mut out = String::from("file://");
    for &b in path.to_string_lossy().as_bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// How to instantiate ([`Fmu::instantiate_with`]).
#[derive(Default)]
pub struct InstanceOptions {
    /// `visible` argument of `fmi2Instantiate` (the FMU may show a window).
    pub visible: bool,
    /// `loggingOn` argument of `fmi2Instantiate`; also starts collecting
    /// messages for [`CoSimulationInstance::take_log`].
    pub logging_on: bool,
    /// Every FMI call of the instance, with arguments and status, from
    /// `fmi2Instantiate` to `fmi2FreeInstance` (fmpy's `fmi_call_logger`).
    pub call_logger: Option<CallLogger>,
    /// Every message the FMU logs, as it logs it (they also go to the `log`
    /// crate and the error reports, as without a handler).
    pub message_handler: Option<MessageHandler>,
}

impl std::fmt::Debug for InstanceOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InstanceOptions")
            .field("visible", &self.visible)
            .field("logging_on", &self.logging_on)
            .field("call_logger", &self.call_logger.is_some())
            .field("message_handler", &self.message_handler.is_some())
            .finish()
    }
}

/// An opened FMU: unpacked into a private temporary directory (removed when
/// the last of this value and its instances is dropped) or into the unpack
/// cache ([`OpenOptions::unpack_cache`]), its model description parsed and
/// its `linux64` library loaded.
#[derive(Debug)]
pub struct Fmu {
    shared: Arc<FmuShared>,
}

impl Fmu {
    /// Opens an FMU with the default [`OpenOptions`].
    pub fn open(path: impl AsRef<Path>) -> Result<Fmu, Fmi2Error> {
        Self::open_with(path, &OpenOptions::default())
    }

    /// Opens an FMU with explicit limits.
    pub fn open_with(path: impl AsRef<Path>, options: &OpenOptions) -> Result<Fmu, Fmi2Error> {
        let path = path.as_ref();
        let dir = match &options.unpack_cache {
            Some(root) => unpack_cache::unpack_cached(path, root, options)?.0,
            None => {
                let dir = tempfile::Builder::new()
                    .prefix("fmi2-")
                    .tempdir()
                    .map_err(|source| Fmi2Error::Io {
                        path: std::env::temp_dir(),
                        source,
                    })?;
                archive::unpack(path, dir.path(), options)?;
                UnpackedDir::Temp(dir)
            }
        };

        let md_path = dir.path().join("modelDescription.xml");
        if !md_path.is_file() {
            return Err(Fmi2Error::MissingModelDescription);
        }
        let xml = fs::read(&md_path).map_err(|source| Fmi2Error::Io {
            path: md_path.clone(),
            source,
        })?;
        let md = ModelDescription::parse(&xml)?;
        let cs = md.co_simulation.clone().ok_or(Fmi2Error::NotCoSimulation {
            model_exchange_only: md.model_exchange.is_some(),
        })?;

        let platforms = list_platforms(&dir.path().join("binaries"));
        let library_path: PathBuf = dir
            .path()
            .join("binaries")
            .join(PLATFORM)
            .join(format!("{}.so", cs.model_identifier));
        if !library_path.is_file() {
            return Err(Fmi2Error::NoBinaryForPlatform {
                platform: PLATFORM.to_string(),
                model_identifier: cs.model_identifier.clone(),
                present: platforms,
            });
        }
        let library = ffi::Library::load(
            &library_path,
            Capabilities {
                get_set_state: cs.can_get_and_set_fmu_state,
                serialize_state: cs.can_serialize_fmu_state,
                directional_derivative: cs.provides_directional_derivative,
            },
        )?;
        log::debug!(
            target: "fmi2",
            "loaded {} (types platform {}, FMI version {})",
            library_path.display(),
            library.types_platform(),
            library.version()
        );

        let names = md
            .model_variables
            .iter()
            .enumerate()
            .map(|(i, v)| (v.name.clone(), i))
            .collect();
        let tables = VrTables::build(&md);
        let nul = |what: &str| Fmi2Error::NulInString {
            what: what.to_string(),
        };
        let guid = CString::new(md.guid.clone()).map_err(|_| nul("the guid"))?;
        let resource_uri = CString::new(file_uri(&dir.path().join("resources")))
            .map_err(|_| nul("the resource path"))?;
        Ok(Fmu {
            shared: Arc::new(FmuShared {
                md,
                names,
                tables,
                platforms,
                guid,
                resource_uri,
                library: Arc::new(library),
                dir,
            }),
        })
    }

    /// The parsed `modelDescription.xml`.
    pub fn model_description(&self) -> &ModelDescription {
        &self.shared.md
    }

    /// Where the archive was unpacked (removed when the `Fmu` and all its
    /// instances are dropped).
    pub fn unpacked_dir(&self) -> &Path {
        self.shared.dir.path()
    }

    /// The folders under `binaries/`, sorted (e.g. `["darwin64", "linux64"]`).
    pub fn platforms(&self) -> &[String] {
        &self.shared.platforms
    }

    /// The variable of that name, or an error suggesting near names.
    pub fn variable(&self, name: &str) -> Result<&ScalarVariable, Fmi2Error> {
        let i = self.shared.variable_index(name)?;
        Ok(&self.shared.md.model_variables[i])
    }

    /// Creates a co-simulation instance (`fmi2Instantiate`).
    ///
    /// Refused while another instance is alive when the FMU declares
    /// `canBeInstantiatedOnlyOncePerProcess`.
    pub fn instantiate(
        &self,
        instance_name: &str,
        visible: bool,
        logging_on: bool,
    ) -> Result<CoSimulationInstance, Fmi2Error> {
        self.instantiate_with(
            instance_name,
            InstanceOptions {
                visible,
                logging_on,
                ..InstanceOptions::default()
            },
        )
    }

    /// Creates a co-simulation instance (`fmi2Instantiate`) with a call
    /// trace or a message handler ([`InstanceOptions`]).
    pub fn instantiate_with(
        &self,
        instance_name: &str,
        options: InstanceOptions,
    ) -> Result<CoSimulationInstance, Fmi2Error> {
        let InstanceOptions {
            visible,
            logging_on,
            mut call_logger,
            message_handler,
        } = options;
        let shared = &self.shared;
        let cs = shared.co_simulation();
        let name = CString::new(instance_name).map_err(|_| Fmi2Error::NulInString {
            what: format!("instance name {instance_name:?}"),
        })?;
        let sink = Arc::new(LogSink::with_handler(logging_on, message_handler));
        let raw = RawInstance::instantiate(
            &shared.library,
            cs.can_be_instantiated_only_once_per_process,
            &name,
            &shared.guid,
            &shared.resource_uri,
            visible,
            logging_on,
            sink.clone(),
        );
        if let Some(log) = call_logger.as_mut() {
            let fmi_bool = |b: bool| if b { "fmi2True" } else { "fmi2False" };
            log(&format!(
                "fmi2Instantiate(instanceName={instance_name:?}, fmuType=fmi2CoSimulation, \
                 fmuGUID={:?}, fmuResourceLocation={:?}, visible={}, loggingOn={}) -> {}",
                shared.md.guid,
                shared.resource_uri.to_string_lossy(),
                fmi_bool(visible),
                fmi_bool(logging_on),
                match &raw {
                    Ok(_) => "instance",
                    Err(InstantiateError::Null) => "NULL",
                    Err(InstantiateError::AlreadyLive) => "not called (an instance is alive)",
                }
            ));
        }
        let raw = raw.map_err(|e| match e {
            InstantiateError::AlreadyLive => Fmi2Error::AlreadyInstantiated {
                model_identifier: cs.model_identifier.clone(),
            },
            InstantiateError::Null => Fmi2Error::InstantiationFailed {
                instance_name: instance_name.to_string(),
                messages: sink.drain_recent(),
            },
        })?;
        log::debug!(target: "fmi2", "instantiated '{instance_name}' from {}", raw.library_path().display());
        Ok(CoSimulationInstance::new(
            raw,
            shared.clone(),
            instance_name.to_string(),
            Phase::Instantiated,
            call_logger,
        ))
    }
}

fn list_platforms(binaries: &Path) -> Vec<String> {
    let mut out: Vec<String> = fs::read_dir(binaries)
        .map(|rd| {
            rd.filter_map(Result::ok)
                .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions_rank_close_names_first() {
        let names = ["P_total", "P_ref", "v", "k_in", "tcl1.T"];
        let s = suggest("P_totl", names.iter().copied());
        assert_eq!(s.first().map(String::as_str), Some("P_total"));
        assert!(suggest("completely_different_zzz", names.iter().copied()).is_empty());
        assert_eq!(suggest("K_IN", names.iter().copied())[0], "k_in");
    }

    #[test]
    fn file_uri_percent_encodes_special_characters() {
        assert_eq!(file_uri(Path::new("/tmp/a b/res")), "file:///tmp/a%20b/res");
    }
}
