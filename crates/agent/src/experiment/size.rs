//! Bounds on what an experiment may ask for: runs whose size is absurd
//! (almost always a typo in the step or the episode length) are refused
//! with their estimate unless forced, and thread counts beyond what can be
//! used are clamped.

use crate::error::AgentError;

/// Steps of one episode (warm-up included) beyond which a run is refused.
pub const MAX_STEPS_PER_EPISODE: u64 = 100_000_000;
/// Steps of the whole run beyond which it is refused.
pub const MAX_TOTAL_STEPS: u64 = 10_000_000_000;
/// Memory of the trajectories held at once (one per worker) beyond which a
/// run is refused.
pub const MAX_TRAJECTORY_BYTES: u64 = 8 << 30;

/// What a run would do, estimated before it starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RunSize {
    pub episodes: u64,
    /// Longest episode, in steps, warm-up included.
    pub steps_per_episode: u64,
    /// Values recorded per step (time, read variables, actions).
    pub values_per_step: u64,
    pub threads: u64,
}

impl RunSize {
    fn total_steps(&self) -> u64 {
        self.episodes.saturating_mul(self.steps_per_episode)
    }

    /// Bytes of the trajectories (and metric samples) held at once.
    fn memory(&self) -> u64 {
        self.steps_per_episode
            .saturating_mul(self.values_per_step + 1)
            .saturating_mul(8)
            .saturating_mul(self.threads.max(1))
    }

    /// Refuse an absurd run (unless `force`), saying how big it is.
    pub fn check(&self, label: &str, force: bool) -> Result<(), AgentError> {
        let (total, memory) = (self.total_steps(), self.memory());
        if force
            || (self.steps_per_episode <= MAX_STEPS_PER_EPISODE
                && total <= MAX_TOTAL_STEPS
                && memory <= MAX_TRAJECTORY_BYTES)
        {
            return Ok(());
        }
        Err(AgentError::TooLarge(format!(
            "this {label} would simulate {} episode(s) of up to {} steps ({:.3e} steps in \
             all) and hold about {} of trajectories in memory ({} worker(s)); the limits are \
             {MAX_STEPS_PER_EPISODE:.0e} steps per episode, {MAX_TOTAL_STEPS:.0e} steps in all \
             and {}: check the step (env.dt, time.step) and the episode length, or pass --force \
             to run it anyway",
            self.episodes,
            self.steps_per_episode,
            total as f64,
            human_bytes(memory),
            self.threads.max(1),
            human_bytes(MAX_TRAJECTORY_BYTES),
        )))
    }
}

/// `b` bytes in binary units.
pub(crate) fn human_bytes(b: u64) -> String {
    const UNITS: [&str; 7] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut x = b as f64;
    let mut u = 0;
    while x >= 1024.0 && u + 1 < UNITS.len() {
        x /= 1024.0;
        u += 1;
    }
    format!("{x:.1} {}", UNITS[u])
}

/// The worker threads to use for `requested` (0 = one per core) when at
/// most `tasks` tasks can run at once, and a note when a requested count
/// is lowered.
pub(crate) fn effective_threads(
    requested: usize,
    tasks: usize,
    cores: usize,
) -> (usize, Option<String>) {
    let cores = cores.max(1);
    let tasks = tasks.max(1);
    let wanted = if requested == 0 { cores } else { requested };
    let used = wanted.min(cores).min(tasks);
    let note = (requested != 0 && used < requested).then(|| {
        format!(
            "--threads {requested}: using {used} ({cores} core(s), at most {tasks} task(s) at a \
             time; results do not depend on it)"
        )
    });
    (used, note)
}

/// Cores available to this process.
pub(crate) fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_counts_are_clamped_to_cores_and_tasks_with_a_note() {
        assert_eq!(effective_threads(10_000, 2, 2).0, 2);
        assert!(effective_threads(10_000, 2, 2)
            .1
            .unwrap()
            .contains("--threads 10000: using 2"));
        assert_eq!(effective_threads(0, 100, 4), (4, None));
        assert_eq!(effective_threads(0, 1, 4), (1, None));
        assert_eq!(effective_threads(2, 100, 4), (2, None));
        assert_eq!(effective_threads(3, 2, 8).0, 2);
    }

    #[test]
    fn an_absurd_run_is_refused_with_its_estimate_unless_forced() {
        let size = RunSize {
            episodes: 4,
            steps_per_episode: 200_000_000_000,
            values_per_step: 4,
            threads: 2,
        };
        let e = size.check("baseline", false).unwrap_err().to_string();
        assert!(
            e.contains("4 episode(s) of up to 200000000000 steps"),
            "{e}"
        );
        assert!(e.contains("8.000e11 steps in all"), "{e}");
        assert!(e.contains("TiB"), "{e}");
        assert!(e.contains("--force"), "{e}");
        size.check("baseline", true).unwrap();
        let fine = RunSize {
            steps_per_episode: 200,
            ..size
        };
        fine.check("baseline", false).unwrap();
    }
}
