//! What a model is, for a run's fingerprint (`fingerprint.json`): a
//! resumed run must be on the very same model.

use sha2::{Digest, Sha256};

use crate::{Model, ModelError};

/// The native feeder's identity (the model is this workspace's
/// `tcl-model`, of the workspace's version).
pub fn native_identity(tcls: usize) -> agent::SimulatorIdentity {
    agent::SimulatorIdentity::new("native-feeder")
        .with("crate", "tcl-model")
        .with("version", env!("CARGO_PKG_VERSION"))
        .with("tcls", tcls.to_string())
}

impl Model {
    /// The model's identity: an FMU's GUID, model name and the SHA-256 of
    /// its file (isolated or not, the same FMU), or the native feeder's.
    pub fn identity(&self) -> Result<agent::SimulatorIdentity, ModelError> {
        let (path, md) = match self {
            Model::Native { tcls } => return Ok(native_identity(*tcls)),
            Model::Fmu { fmu, path, .. } => (path, fmu.model_description()),
            Model::Isolated { path, md, .. } => (path, md.as_ref()),
        };
        let bytes = std::fs::read(path).map_err(|e| ModelError::Io {
            what: "reading",
            path: path.clone(),
            source: e,
        })?;
        Ok(agent::SimulatorIdentity::new("fmu")
            .with("guid", md.guid.clone())
            .with("model", md.model_name.clone())
            .with("sha256", crate::cache::hex(&Sha256::digest(&bytes))))
    }
}
