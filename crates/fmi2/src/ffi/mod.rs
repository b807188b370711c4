//! The only module with `unsafe` code: FMI 2.0 C types, library loading,
//! symbol resolution and thin call wrappers.
//!
//! The declarations below are written from the FMI 2.0 standard's function
//! descriptions (section 2.1 and 4.2): every FMI 2.0 type is a C `int`,
//! `unsigned int`, `double`, `char*` or `void*` on Linux x86-64, and every
//! enumeration is passed as `int`.
//!
//! Soundness rests on four invariants kept here:
//! 1. Function pointers are copied out of the `libloading::Library` and
//!    stored in [`Library`] next to it; every holder of a pointer holds an
//!    `Arc<Library>`, so the code cannot be unloaded while callable.
//! 2. An instance's callback struct, logger environment and log sink are
//!    boxed/`Arc`ed and outlive `fmi2FreeInstance`.
//! 3. A component is only used through `&mut RawInstance` (one call at a
//!    time), and FMU states are freed on the instance's own thread (states
//!    dropped elsewhere are queued, see [`StateRegistry`]).
//! 4. Slices passed to the FMU are checked to have the lengths we announce.

// One `unsafe`-allowed module (see `lib.rs`), in sections: the C types,
// the library and its function table, FMU states, and the instance calls.
mod c_types;
mod co_simulation;
mod instance;
mod library;
mod model_exchange;
mod state;

pub(crate) use c_types::RawBoolean;
pub use c_types::{EventInfo, Interface, StatusKind};
#[cfg(feature = "bench-internals")]
pub use instance::RawDirect;
pub(crate) use instance::{InstantiateError, RawInstance};
pub(crate) use library::{Capabilities, Library, Wanted};
pub use state::FmuState;
