//! [`Fmu`]: an unpacked, parsed and loaded FMU, ready to instantiate.

use std::collections::HashMap;
use std::ffi::CString;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::archive::{self, OpenOptions};
use crate::error::{Fmi2Error, Phase};
use crate::ffi::{self, Capabilities, InstantiateError, Interface, RawInstance, Wanted};
use crate::instance::{
    settable_phases, CoSimulationInstance, Instance, InterfaceKind, ModelExchangeInstance,
};
use crate::logging::{CallLogger, LogSink, MessageHandler};
use crate::model_description::{ModelDescription, Problem, ScalarVariable, VariableType};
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
    /// See [`Fmu::model_description_warnings`].
    pub md_warnings: Vec<Problem>,
    pub names: HashMap<String, usize>,
    pub tables: VrTables,
    pub platforms: Vec<String>,
    pub guid: CString,
    pub resource_uri: CString,
    /// The library of the CoSimulation element, if declared.
    pub cs_library: Option<Arc<ffi::Library>>,
    /// The library of the ModelExchange element, if declared (the same
    /// `Arc` as `cs_library` when both name the same model identifier).
    pub me_library: Option<Arc<ffi::Library>>,
    // Declared last so it is removed (or released) after the library is
    // unloaded.
    pub dir: UnpackedDir,
}

/// The capability flags of one interface element (`CoSimulation` or
/// `ModelExchange`), which may differ between the two.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct InterfaceFlags {
    pub can_get_and_set_fmu_state: bool,
    pub can_serialize_fmu_state: bool,
    pub provides_directional_derivative: bool,
    pub can_be_instantiated_only_once_per_process: bool,
}

impl FmuShared {
    /// The flags of `interface`'s element (all false when not declared).
    pub fn flags(&self, interface: Interface) -> InterfaceFlags {
        match interface {
            Interface::CoSimulation => self.md.co_simulation.as_ref().map(|c| InterfaceFlags {
                can_get_and_set_fmu_state: c.can_get_and_set_fmu_state,
                can_serialize_fmu_state: c.can_serialize_fmu_state,
                provides_directional_derivative: c.provides_directional_derivative,
                can_be_instantiated_only_once_per_process: c
                    .can_be_instantiated_only_once_per_process,
            }),
            Interface::ModelExchange => self.md.model_exchange.as_ref().map(|m| InterfaceFlags {
                can_get_and_set_fmu_state: m.can_get_and_set_fmu_state,
                can_serialize_fmu_state: m.can_serialize_fmu_state,
                provides_directional_derivative: m.provides_directional_derivative,
                can_be_instantiated_only_once_per_process: m
                    .can_be_instantiated_only_once_per_process,
            }),
        }
        .unwrap_or_default()
    }

    /// The model identifier of `interface`'s element.
    pub fn model_identifier(&self, interface: Interface) -> &str {
        match interface {
            Interface::CoSimulation => self.md.co_simulation.as_ref().map(|c| &c.model_identifier),
            Interface::ModelExchange => {
                self.md.model_exchange.as_ref().map(|m| &m.model_identifier)
            }
        }
        .map_or("", String::as_str)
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
        let (md, md_warnings) = ModelDescription::parse_with_warnings(&xml)?;
        if md.co_simulation.is_none() && md.model_exchange.is_none() {
            return Err(Fmi2Error::NoInterface);
        }
        let platforms = list_platforms(&dir.path().join("binaries"));
        let (cs_library, me_library) = load_libraries(&md, dir.path(), &platforms)?;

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
                md_warnings,
                names,
                tables,
                platforms,
                guid,
                resource_uri,
                cs_library,
                me_library,
                dir,
            }),
        })
    }

    /// The parsed `modelDescription.xml`.
    pub fn model_description(&self) -> &ModelDescription {
        &self.shared.md
    }

    /// The model description's problems that do not stop the FMU from
    /// being used ([`ModelDescription::parse_with_warnings`]).
    pub fn model_description_warnings(&self) -> &[Problem] {
        &self.shared.md_warnings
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

    /// The interfaces the FMU declares and whose functions its library
    /// exports, co-simulation first.
    pub fn interfaces(&self) -> Vec<Interface> {
        let mut out = Vec::with_capacity(2);
        if self.shared.cs_library.is_some() {
            out.push(Interface::CoSimulation);
        }
        if self
            .shared
            .me_library
            .as_ref()
            .is_some_and(|l| l.provides(Interface::ModelExchange))
        {
            out.push(Interface::ModelExchange);
        }
        out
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
        self.instantiate_interface(instance_name, options)
    }

    /// Creates a model-exchange instance (`fmi2Instantiate` with
    /// `fmi2ModelExchange`): the caller integrates the model (see
    /// [`ModelExchangeInstance`]).
    pub fn instantiate_model_exchange(
        &self,
        instance_name: &str,
        options: InstanceOptions,
    ) -> Result<ModelExchangeInstance, Fmi2Error> {
        self.instantiate_interface(instance_name, options)
    }

    fn instantiate_interface<K: InterfaceKind>(
        &self,
        instance_name: &str,
        options: InstanceOptions,
    ) -> Result<Instance<K>, Fmi2Error> {
        let InstanceOptions {
            visible,
            logging_on,
            mut call_logger,
            message_handler,
        } = options;
        let shared = &self.shared;
        let interface = K::INTERFACE;
        let library = match interface {
            Interface::CoSimulation => shared.cs_library.as_ref(),
            Interface::ModelExchange => shared.me_library.as_ref(),
        }
        .ok_or(Fmi2Error::InterfaceNotDeclared {
            interface,
            declared: self.interfaces(),
        })?;
        let name = CString::new(instance_name).map_err(|_| Fmi2Error::NulInString {
            what: format!("instance name {instance_name:?}"),
        })?;
        let sink = Arc::new(LogSink::with_handler(logging_on, message_handler));
        let raw = RawInstance::instantiate(
            library,
            interface,
            shared
                .flags(interface)
                .can_be_instantiated_only_once_per_process,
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
                "fmi2Instantiate(instanceName={instance_name:?}, fmuType={}, \
                 fmuGUID={:?}, fmuResourceLocation={:?}, visible={}, loggingOn={}) -> {}",
                interface.fmi_type_name(),
                shared.md.guid,
                shared.resource_uri.to_string_lossy(),
                fmi_bool(visible),
                fmi_bool(logging_on),
                match &raw {
                    Ok(_) => "instance",
                    Err(InstantiateError::Null) => "NULL",
                    Err(InstantiateError::AlreadyLive) => "not called (an instance is alive)",
                    Err(InstantiateError::Unsupported) => {
                        "not called (the library lacks functions of this interface)"
                    }
                }
            ));
        }
        let raw = raw.map_err(|e| match e {
            InstantiateError::AlreadyLive => Fmi2Error::AlreadyInstantiated {
                model_identifier: shared.model_identifier(interface).to_string(),
            },
            InstantiateError::Null => Fmi2Error::InstantiationFailed {
                instance_name: instance_name.to_string(),
                messages: sink.drain_recent(),
            },
            InstantiateError::Unsupported => Fmi2Error::InterfaceUnavailable {
                interface,
                library: library.path().to_path_buf(),
            },
        })?;
        log::debug!(target: "fmi2", "instantiated '{instance_name}' ({interface}) from {}", raw.library_path().display());
        Ok(Instance::new(
            raw,
            shared.clone(),
            instance_name.to_string(),
            Phase::Instantiated,
            call_logger,
        ))
    }
}

/// Loads the library of each declared interface (once when both name the
/// same model identifier).
#[allow(clippy::type_complexity)]
fn load_libraries(
    md: &ModelDescription,
    dir: &Path,
    platforms: &[String],
) -> Result<(Option<Arc<ffi::Library>>, Option<Arc<ffi::Library>>), Fmi2Error> {
    let cs = md.co_simulation.as_ref();
    let me = md.model_exchange.as_ref();
    let path_of = |identifier: &str| -> Result<PathBuf, Fmi2Error> {
        let p = dir
            .join("binaries")
            .join(PLATFORM)
            .join(format!("{identifier}.so"));
        if p.is_file() {
            Ok(p)
        } else {
            Err(Fmi2Error::NoBinaryForPlatform {
                platform: PLATFORM.to_string(),
                model_identifier: identifier.to_string(),
                present: platforms.to_vec(),
            })
        }
    };
    let load = |path: &Path, caps: Capabilities, wanted: Wanted| {
        let library = ffi::Library::load(path, caps, wanted)?;
        log::debug!(
            target: "fmi2",
            "loaded {} (types platform {}, FMI version {})",
            path.display(),
            library.types_platform(),
            library.version()
        );
        Ok::<_, Fmi2Error>(Arc::new(library))
    };
    let cs_caps = cs.map(|c| Capabilities {
        get_set_state: c.can_get_and_set_fmu_state,
        serialize_state: c.can_serialize_fmu_state,
        directional_derivative: c.provides_directional_derivative,
    });
    let me_caps = me.map(|m| Capabilities {
        get_set_state: m.can_get_and_set_fmu_state,
        serialize_state: m.can_serialize_fmu_state,
        directional_derivative: m.provides_directional_derivative,
    });
    // An ME element next to a CS one is optional to us: a library that
    // lacks its functions still opens for co-simulation.
    let me_required = cs.is_none();
    match (cs, me) {
        (Some(c), Some(m)) if c.model_identifier == m.model_identifier => {
            let (a, b) = (cs_caps.unwrap_or_default(), me_caps.unwrap_or_default());
            let caps = Capabilities {
                get_set_state: a.get_set_state || b.get_set_state,
                serialize_state: a.serialize_state || b.serialize_state,
                directional_derivative: a.directional_derivative || b.directional_derivative,
            };
            let lib = load(
                &path_of(&c.model_identifier)?,
                caps,
                Wanted {
                    cs: true,
                    me: true,
                    me_required,
                },
            )?;
            Ok((Some(lib.clone()), Some(lib)))
        }
        _ => {
            let cs_lib = match cs {
                Some(c) => Some(load(
                    &path_of(&c.model_identifier)?,
                    cs_caps.unwrap_or_default(),
                    Wanted {
                        cs: true,
                        ..Wanted::default()
                    },
                )?),
                None => None,
            };
            let me_lib = match me {
                Some(m) => match path_of(&m.model_identifier) {
                    Ok(path) => Some(load(
                        &path,
                        me_caps.unwrap_or_default(),
                        Wanted {
                            cs: false,
                            me: true,
                            me_required,
                        },
                    )?),
                    Err(e) if me_required => return Err(e),
                    Err(e) => {
                        log::warn!(target: "fmi2", "the Model Exchange interface is unusable: {e}");
                        None
                    }
                },
                None => None,
            };
            Ok((cs_lib, me_lib))
        }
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
