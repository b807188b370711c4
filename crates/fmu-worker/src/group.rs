//! The worker's process group: the worker leads a group of its own, so
//! that whatever the FMU forks is in it and ends with it.
//!
//! The parent notices the worker's death by its pid, not by its socket
//! (which a forked child of the FMU may hold open): [`exited`] looks
//! without reaping, so the group is killed while the worker is still a
//! zombie and its id cannot have been reused.

use std::process::Child;

use rustix::process::{Pid, Signal, WaitId, WaitIdOptions};

/// Whether `child` has ended (it stays waitable: not reaped). One that is
/// no longer ours to wait for (reaped already) has ended too.
pub(crate) fn exited(child: &Child) -> bool {
    let Some(pid) = pid_of(child) else {
        return true;
    };
    !matches!(
        rustix::process::waitid(
            WaitId::Pid(pid),
            WaitIdOptions::EXITED | WaitIdOptions::NOHANG | WaitIdOptions::NOWAIT,
        ),
        Ok(None)
    )
}

/// SIGKILL to every process of the group `child` leads (the worker and
/// what its FMU forked); nothing if it is gone already.
pub(crate) fn kill(child: &Child) {
    if let Some(pid) = pid_of(child) {
        // ESRCH: the group is empty already.
        let _ = rustix::process::kill_process_group(pid, Signal::KILL);
    }
}

/// The child's pid, never init's (`kill(-1)` would signal every process).
fn pid_of(child: &Child) -> Option<Pid> {
    let raw = i32::try_from(child.id()).ok()?;
    (raw > 1).then(|| Pid::from_raw(raw)).flatten()
}

/// In the worker: end the whole group it leads (itself included), for
/// when its parent is gone. A worker that does not lead its group (started
/// by hand, or by an older parent) ends only itself.
pub(crate) fn end_own_group() -> ! {
    let me = rustix::process::getpid();
    if rustix::process::getpgrp() == me {
        let _ = rustix::process::kill_current_process_group(Signal::KILL);
    }
    std::process::exit(3)
}
