//! Instances alive in this process of FMUs that declare
//! `canBeInstantiatedOnlyOncePerProcess`: a front end that makes instances
//! on demand (the Python module) claims one before instantiating, so a
//! second is refused with a message instead of breaking the first.

use std::collections::HashSet;
use std::path::PathBuf;
use std::sync::Mutex;

use crate::{Model, ModelError};

/// FMUs that allow one instance per process and have one alive.
static LIVE_SINGLE_INSTANCE: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);

/// Held while an instance of a one-instance-per-process FMU is alive.
pub struct InstanceGuard(Option<PathBuf>);

impl Drop for InstanceGuard {
    fn drop(&mut self) {
        if let Some(p) = self.0.take() {
            if let Some(set) = LIVE_SINGLE_INSTANCE
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .as_mut()
            {
                set.remove(&p);
            }
        }
    }
}

impl Model {
    /// The right to one more instance: for an FMU in this process that
    /// allows one instance per process, refused while another is alive.
    pub fn claim_instance(&self) -> Result<InstanceGuard, ModelError> {
        let Model::Fmu { path, .. } = self else {
            return Ok(InstanceGuard(None));
        };
        if !self.capabilities().one_instance_per_process {
            return Ok(InstanceGuard(None));
        }
        let mut live = LIVE_SINGLE_INSTANCE
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if !live.get_or_insert_with(HashSet::new).insert(path.clone()) {
            return Err(ModelError::InstanceAlive {
                model: self.describe(),
            });
        }
        Ok(InstanceGuard(Some(path.clone())))
    }
}
