//! FMU states (`fmi2FMUstate`) and the registry that frees them on their
//! instance's thread (invariant 3).

use std::ptr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use super::c_types::*;

/// Shared between an instance and its [`FmuState`]s: states dropped while
/// the instance lives are queued here and freed by the instance on its own
/// thread; once the instance is gone its states are already invalid.
#[derive(Debug, Default)]
pub(super) struct StateRegistry {
    pub(super) inner: Mutex<RegistryInner>,
    pub(super) pending: AtomicBool,
}

#[derive(Debug, Default)]
pub(super) struct RegistryInner {
    pub(super) instance_alive: bool,
    pub(super) graveyard: Vec<SendPtr>,
}

#[derive(Debug)]
pub(super) struct SendPtr(pub(super) StatePtr);
// SAFETY: the pointer is an opaque handle that Rust never dereferences; it is
// only passed back to the FMU by the owning instance (invariant 3).
unsafe impl Send for SendPtr {}

/// A snapshot of an instance's state (`fmi2FMUstate`), taken with
/// [`crate::CoSimulationInstance::get_fmu_state`]. Freed (`fmi2FreeFMUstate`)
/// when dropped or via [`crate::CoSimulationInstance::free_fmu_state`].
#[derive(Debug)]
pub struct FmuState {
    pub(super) ptr: StatePtr,
    pub(super) registry: Arc<StateRegistry>,
    /// Wrapper communication time when taken (None when deserialised).
    pub(super) time: Option<f64>,
}

impl FmuState {
    /// The wrapper's communication time when the state was taken.
    pub(crate) fn time(&self) -> Option<f64> {
        self.time
    }
}

// SAFETY: FmuState holds an opaque pointer that is only handed to the FMU by
// the instance that created it (through `&mut RawInstance`); dropping it on
// another thread only queues the pointer under a mutex.
unsafe impl Send for FmuState {}
// SAFETY: `&FmuState` exposes nothing but the opaque pointer value.
unsafe impl Sync for FmuState {}

impl Drop for FmuState {
    fn drop(&mut self) {
        if self.ptr.is_null() {
            return;
        }
        let mut inner = self
            .registry
            .inner
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        if inner.instance_alive {
            inner.graveyard.push(SendPtr(self.ptr));
            self.registry.pending.store(true, Ordering::Release);
        }
        self.ptr = ptr::null_mut();
    }
}
