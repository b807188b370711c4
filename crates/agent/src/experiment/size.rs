//! Bounds on what an experiment may ask for: runs whose size is absurd
//! (almost always a typo in the step or the episode length) are refused
//! with their estimate unless forced, and thread counts beyond what can be
//! used are clamped.

use crate::error::AgentError;

/// A run, a Q table or a state space too big to run or to count; every
/// variant says how big it is and what to change.
#[derive(Debug, thiserror::Error)]
pub enum SizeError {
    /// A Q table beyond what can be allocated at all (`--force` or not).
    #[error(
        "a Q table of {} entries (states x actions) cannot be allocated: reduce the \
         observations' bins or levels, or the actions",
        entries_text(*entries)
    )]
    QTableUnallocatable {
        /// `None`: more than can be counted.
        entries: Option<u64>,
    },
    /// A Q table beyond [`MAX_QTABLE_ENTRIES`], run only with `--force`.
    #[error(
        "a Q table of {entries} entries (states x actions) needs {} for each of {agents} \
         agent(s); the limit is {MAX_QTABLE_ENTRIES:.0e} entries: reduce the observations' \
         bins or levels, or the actions, or pass --force to run it anyway",
        human_bytes(entries.saturating_mul(QTABLE_ENTRY_BYTES))
    )]
    QTableOverLimit { entries: u64, agents: u64 },
    /// A run beyond the step or memory limits, run only with `--force`.
    #[error(
        "this {label} would simulate {episodes} episode(s) of up to {steps_per_episode} steps \
         ({:.3e} steps in all) and hold about {} in memory (trajectories of {workers} \
         worker(s){}); the limits are {MAX_STEPS_PER_EPISODE:.0e} steps per episode, \
         {MAX_TOTAL_STEPS:.0e} steps in all and {}: check the step (env.dt, time.step), the \
         episode length and the bins, or pass --force to run it anyway",
        *total_steps as f64,
        human_bytes(*memory),
        tables_text(*q_tables, *q_table_entries),
        human_bytes(MAX_TRAJECTORY_BYTES)
    )]
    RunOverLimit {
        /// What runs: `baseline`, `training run`, ...
        label: String,
        episodes: u64,
        steps_per_episode: u64,
        total_steps: u64,
        /// Bytes held at once.
        memory: u64,
        workers: u64,
        /// Q tables held until the run ends (0: no tabular agent).
        q_tables: u64,
        /// Entries of each (`None`: more than can be counted).
        q_table_entries: Option<u64>,
    },
    /// A Q table whose entry count overflows.
    #[error("a Q table of {n_states} states x {n_actions} actions cannot be allocated")]
    QTableStates { n_states: usize, n_actions: usize },
    /// Observations whose state count overflows.
    #[error(
        "the observations make {} states: too many to count",
        radices.iter().map(usize::to_string).collect::<Vec<_>>().join(" x ")
    )]
    StateCount {
        /// The number of values of each observation.
        radices: Vec<usize>,
    },
}

/// `entries` as a number, or `more than 2^64`.
fn entries_text(entries: Option<u64>) -> String {
    entries.map_or("more than 2^64".into(), |e| e.to_string())
}

/// ` and N Q table(s) of E entries`, or nothing without a tabular agent.
fn tables_text(q_tables: u64, entries: Option<u64>) -> String {
    if q_tables > 0 {
        format!(
            " and {q_tables} Q table(s) of {} entries",
            entries_text(entries)
        )
    } else {
        String::new()
    }
}

/// Steps of one episode (warm-up included) beyond which a run is refused.
pub const MAX_STEPS_PER_EPISODE: u64 = 100_000_000;
/// Steps of the whole run beyond which it is refused.
pub const MAX_TOTAL_STEPS: u64 = 10_000_000_000;
/// Memory of the trajectories held at once (one per worker) beyond which a
/// run is refused.
pub const MAX_TRAJECTORY_BYTES: u64 = 8 << 30;

/// Bytes of one Q-table entry: its value and its visit count.
pub const QTABLE_ENTRY_BYTES: u64 = 16;
/// Entries of one Q table (states x actions) beyond which a run is refused.
pub const MAX_QTABLE_ENTRIES: u64 = 100_000_000;
/// Entries of one Q table that could not be allocated at all, even with
/// `--force`.
pub const ALLOCATABLE_QTABLE_ENTRIES: u64 = isize::MAX as u64 / QTABLE_ENTRY_BYTES;

/// The Q tables of a run: `entries` each (`None`: more than can be
/// counted), `agents` of them held until the run ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Tables {
    pub entries: Option<u64>,
    pub agents: u64,
}

impl Tables {
    /// No tabular agent (baseline, sweep).
    pub const NONE: Tables = Tables {
        entries: Some(0),
        agents: 0,
    };

    fn bytes(&self) -> u64 {
        self.entries
            .unwrap_or(u64::MAX)
            .saturating_mul(QTABLE_ENTRY_BYTES)
            .saturating_mul(self.agents)
    }

    /// Refuse tables that cannot exist at all (whatever `force` says) and
    /// absurd ones unless `force`.
    pub fn check(&self, force: bool) -> Result<(), AgentError> {
        let entries = self.entries.unwrap_or(u64::MAX);
        if entries > ALLOCATABLE_QTABLE_ENTRIES {
            return Err(SizeError::QTableUnallocatable {
                entries: self.entries,
            }
            .into());
        }
        if force || entries <= MAX_QTABLE_ENTRIES {
            return Ok(());
        }
        Err(SizeError::QTableOverLimit {
            entries,
            agents: self.agents,
        }
        .into())
    }
}

/// What a run would do, estimated before it starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RunSize {
    pub episodes: u64,
    /// Longest episode, in steps, warm-up included.
    pub steps_per_episode: u64,
    /// Values recorded per step (time, read variables, actions).
    pub values_per_step: u64,
    pub threads: u64,
    pub tables: Tables,
}

impl RunSize {
    fn total_steps(&self) -> u64 {
        self.episodes.saturating_mul(self.steps_per_episode)
    }

    /// Bytes of the trajectories (and metric samples) held at once.
    fn trajectory_memory(&self) -> u64 {
        self.steps_per_episode
            .saturating_mul(self.values_per_step + 1)
            .saturating_mul(8)
            .saturating_mul(self.threads.max(1))
    }

    /// Refuse an absurd run (unless `force`), saying how big it is.
    pub fn check(&self, label: &str, force: bool) -> Result<(), AgentError> {
        self.tables.check(force)?;
        let total = self.total_steps();
        let memory = self.trajectory_memory().saturating_add(self.tables.bytes());
        if force
            || (self.steps_per_episode <= MAX_STEPS_PER_EPISODE
                && total <= MAX_TOTAL_STEPS
                && memory <= MAX_TRAJECTORY_BYTES)
        {
            return Ok(());
        }
        Err(SizeError::RunOverLimit {
            label: label.to_string(),
            episodes: self.episodes,
            steps_per_episode: self.steps_per_episode,
            total_steps: total,
            memory,
            workers: self.threads.max(1),
            q_tables: self.tables.agents,
            q_table_entries: self.tables.entries,
        }
        .into())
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
            tables: Tables::NONE,
        };
        let e = size.check("baseline", false).unwrap_err();
        assert!(
            matches!(
                &e,
                AgentError::TooLarge(SizeError::RunOverLimit {
                    episodes: 4,
                    steps_per_episode: 200_000_000_000,
                    total_steps: 800_000_000_000,
                    workers: 2,
                    q_tables: 0,
                    ..
                })
            ),
            "{e:?}"
        );
        let e = e.to_string();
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

    #[test]
    fn q_tables_count_in_the_guard_and_impossible_ones_are_refused_even_forced() {
        let run = |entries: Option<u64>, agents: u64| RunSize {
            episodes: 10,
            steps_per_episode: 100,
            values_per_step: 4,
            threads: 1,
            tables: Tables { entries, agents },
        };
        run(Some(20_000), 5).check("training run", false).unwrap();
        // 4 observations x 100,000 bins x 2 actions: more than 2^64
        let e = run(None, 5).check("training run", true).unwrap_err();
        assert!(
            matches!(
                &e,
                AgentError::TooLarge(SizeError::QTableUnallocatable { entries: None })
            ),
            "{e:?}"
        );
        let e = e.to_string();
        assert!(
            e.contains("more than 2^64") && e.contains("cannot be allocated"),
            "{e}"
        );
        let e = run(Some(u64::MAX / 2), 1)
            .check("training run", true)
            .unwrap_err();
        assert!(e.to_string().contains("cannot be allocated"), "{e}");
        // 1e9 bins x 2 actions: refused with its memory unless forced
        let big = run(Some(2_000_000_000), 5);
        let e = big.check("training run", false).unwrap_err();
        assert!(
            matches!(
                &e,
                AgentError::TooLarge(SizeError::QTableOverLimit {
                    entries: 2_000_000_000,
                    agents: 5
                })
            ),
            "{e:?}"
        );
        let e = e.to_string();
        assert!(
            e.contains("2000000000 entries") && e.contains("29.8 GiB"),
            "{e}"
        );
        assert!(e.contains("--force"), "{e}");
        big.check("training run", true).unwrap();
        // below the entry limit, but too much memory for all agents at once
        let e = run(Some(90_000_000), 10)
            .check("training run", false)
            .unwrap_err();
        assert!(
            e.to_string().contains("10 Q table(s) of 90000000 entries"),
            "{e}"
        );
    }
}
