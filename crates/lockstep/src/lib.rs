//! [`Crew`]: long-lived worker threads, each owning a share of the data,
//! that run one job at a time in lock step with the calling thread, which
//! works on share 0 itself.
//!
//! Why not a thread pool: a vector environment steps its sub-environments
//! every few microseconds, with Python running in between. A pool worker
//! goes to sleep in that gap, and waking a sleeping thread (a futex, and on
//! a virtual machine an interrupt to a halted virtual CPU) cost more than
//! the FMU's 16 µs step on our machine (docs/benchmarks.md, section i).
//! Here both sides wait by spinning for a bounded time ([`SPIN`]) before
//! they sleep, so in a training loop a job is one atomic hand-off each
//! way, and an idle crew still sleeps instead of burning its cores.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_utils::CachePadded;

/// How long a waiting thread spins before it sleeps: well above the gap
/// Python leaves between two steps of a training loop (a few µs), well
/// below anything a person would notice as a busy core.
pub const SPIN: Duration = Duration::from_micros(200);

/// The first part of [`SPIN`], spent spinning without yielding the core.
pub const PURE_SPIN: Duration = Duration::from_micros(20);

/// A counter that one thread raises and another waits for: spinning for at
/// most [`SPIN`], then on a condition variable.
#[derive(Default)]
struct Signal {
    value: AtomicU64,
    sleepers: AtomicUsize,
    lock: Mutex<()>,
    wake: Condvar,
}

impl Signal {
    fn publish(&self, value: u64) {
        // SeqCst on both sides: either the sleeper's increment is seen
        // here, or the sleeper's check under the lock sees `value`.
        self.value.store(value, Ordering::SeqCst);
        if self.sleepers.load(Ordering::SeqCst) > 0 {
            let _guard = lock(&self.lock);
            self.wake.notify_all();
        }
    }

    /// Wait until the value is at least `target`; returns it. Spins for
    /// [`PURE_SPIN`], then also yields the core every 64 checks (so that on
    /// a busy machine the thread it waits for can run) until [`SPIN`], then
    /// sleeps.
    fn wait_for(&self, target: u64) -> u64 {
        let start = Instant::now();
        let mut checks = 0u32;
        loop {
            let v = self.value.load(Ordering::Acquire);
            if v >= target {
                return v;
            }
            checks = checks.wrapping_add(1);
            if checks.is_multiple_of(64) {
                let waited = start.elapsed();
                if waited > SPIN {
                    break;
                }
                if waited > PURE_SPIN {
                    std::thread::yield_now();
                    continue;
                }
            }
            std::hint::spin_loop();
        }
        self.sleepers.fetch_add(1, Ordering::SeqCst);
        let mut guard = lock(&self.lock);
        let v = loop {
            let v = self.value.load(Ordering::SeqCst);
            if v >= target {
                break v;
            }
            guard = self.wake.wait(guard).unwrap_or_else(|e| e.into_inner());
        };
        drop(guard);
        self.sleepers.fetch_sub(1, Ordering::SeqCst);
        v
    }
}

/// A poisoned lock only means a panic elsewhere, which the jobs catch and
/// report themselves; the data stays usable.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// One worker's share and its mailbox.
///
/// Each direction of the hand-off has a cache line of its own (the waiter
/// reads it in a loop): the mailbox with its signal, which the caller
/// writes, and the done signal, which the worker writes. Between two cores
/// of our virtual machine, every line that changes hands costs about
/// 0.2-0.4 µs, so a job touches as few as possible.
struct Share<T, J> {
    mailbox: CachePadded<Mailbox<J>>,
    /// Raised by the worker: job number `n` is done.
    done: CachePadded<Signal>,
    data: Mutex<T>,
}

impl<T, J> Share<T, J> {
    /// Run `job` on the data, catching a panic (the job then counts as
    /// done; what `work` recorded in the data is all the caller learns).
    fn work_on(&self, work: fn(&mut T, &J), job: &J) {
        let mut data = lock(&self.data);
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(&mut data, job)));
    }
}

struct Mailbox<J> {
    job: Mutex<Option<Arc<J>>>,
    /// Raised by the caller: job number `n` is in the mailbox.
    posted: Signal,
    stop: AtomicBool,
}

/// Worker threads that each own one share of the data (`T`) and run the
/// same job (`J`) on it when [`Crew::run`] is called; the calling thread
/// runs the job on share 0. Each crew has threads of its own (sized by its
/// caller, one per core for a vector environment): several crews stepping
/// at once share the cores, and their spinning then costs more than it
/// saves.
pub struct Crew<T: Send + 'static, J: Send + Sync + 'static> {
    shares: Vec<Arc<Share<T, J>>>,
    threads: Vec<JoinHandle<()>>,
    work: fn(&mut T, &J),
    jobs: u64,
}

impl<T: Send + 'static, J: Send + Sync + 'static> Crew<T, J> {
    /// One share per element of `shares`; a thread for each but the first.
    /// `work` must not panic (a panic is caught, and the job counts as
    /// done, but the share's own record of it is whatever `work` left).
    pub fn new(shares: Vec<T>, work: fn(&mut T, &J), name: &str) -> std::io::Result<Self> {
        let shares: Vec<Arc<Share<T, J>>> = shares
            .into_iter()
            .map(|data| {
                Arc::new(Share {
                    mailbox: CachePadded::new(Mailbox {
                        job: Mutex::new(None),
                        posted: Signal::default(),
                        stop: AtomicBool::new(false),
                    }),
                    done: CachePadded::new(Signal::default()),
                    data: Mutex::new(data),
                })
            })
            .collect();
        let mut crew = Crew {
            shares,
            threads: Vec::new(),
            work,
            jobs: 0,
        };
        for (i, share) in crew.shares.iter().enumerate().skip(1) {
            let share = Arc::clone(share);
            let handle = std::thread::Builder::new()
                .name(format!("{name}-{i}"))
                .spawn(move || serve(&share, work))?;
            // On an error above, `crew` drops here and stops the threads
            // spawned so far.
            crew.threads.push(handle);
        }
        Ok(crew)
    }

    /// Run `job` on every share, share 0 on this thread, and return when
    /// all are done.
    pub fn run(&mut self, job: J) {
        self.jobs += 1;
        let n = self.jobs;
        let job = Arc::new(job);
        for share in self.shares.iter().skip(1) {
            *lock(&share.mailbox.job) = Some(Arc::clone(&job));
            share.mailbox.posted.publish(n);
        }
        if let Some(own) = self.shares.first() {
            own.work_on(self.work, &job);
        }
        for share in self.shares.iter().skip(1) {
            share.done.wait_for(n);
        }
    }

    /// The shares, in order, locked (no job runs while they are held).
    pub fn shares(&self) -> Vec<MutexGuard<'_, T>> {
        self.shares.iter().map(|s| lock(&s.data)).collect()
    }
}

/// A worker's life: wait for a job, run it on the share, report it done.
fn serve<T, J>(share: &Share<T, J>, work: fn(&mut T, &J)) {
    /// Reports the job done however the worker leaves it, so that the
    /// caller never waits for a thread that is gone: if something escapes
    /// the `catch_unwind` below (a panic payload whose drop panics), the
    /// unwinding thread still publishes.
    struct Done<'a>(&'a Signal, u64);
    impl Drop for Done<'_> {
        fn drop(&mut self) {
            self.0.publish(self.1);
        }
    }
    let mut seen = 0;
    loop {
        seen = share.mailbox.posted.wait_for(seen + 1);
        if share.mailbox.stop.load(Ordering::SeqCst) {
            return;
        }
        let job = lock(&share.mailbox.job).take();
        let done = Done(&share.done, seen);
        if let Some(job) = &job {
            share.work_on(work, job);
        }
        drop(done);
        // Dropped after the caller is told: the job's last reference may
        // free it here, off the caller's path.
        drop(job);
    }
}

impl<T: Send + 'static, J: Send + Sync + 'static> Drop for Crew<T, J> {
    /// Stop and join the workers, so that every share (and the model
    /// instances in it) is freed before `drop` returns.
    fn drop(&mut self) {
        for share in self.shares.iter().skip(1) {
            share.mailbox.stop.store(true, Ordering::SeqCst);
            share.mailbox.posted.publish(u64::MAX);
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[allow(clippy::ptr_arg)] // `work` takes `&mut T`, and T is Vec<u64> here
    fn add(share: &mut Vec<u64>, job: &u64) {
        for x in share.iter_mut() {
            *x += job;
        }
    }

    #[test]
    fn every_share_runs_every_job_once_in_order() {
        fn log(share: &mut Vec<u64>, job: &u64) {
            share.push(*job);
        }
        let mut crew = Crew::new(vec![Vec::new(), Vec::new(), Vec::new()], log, "t").unwrap();
        for j in 1..=1000u64 {
            crew.run(j);
        }
        let want: Vec<u64> = (1..=1000).collect();
        for share in crew.shares() {
            assert_eq!(*share, want);
        }
    }

    #[test]
    fn a_crew_idle_longer_than_the_spin_wakes_from_sleep_for_the_next_job() {
        let mut crew = Crew::new(vec![vec![0u64], vec![0]], add, "t").unwrap();
        crew.run(1);
        std::thread::sleep(SPIN * 20);
        crew.run(2);
        let got: Vec<u64> = crew.shares().iter().map(|s| s[0]).collect();
        assert_eq!(got, vec![3, 3]);
    }

    #[test]
    fn a_panicking_job_still_completes_and_the_crew_goes_on() {
        fn boom(share: &mut u64, job: &u64) {
            if *job == 2 {
                panic!("job 2 fails on every share");
            }
            *share += 1;
        }
        let mut crew = Crew::new(vec![0u64, 10], boom, "t").unwrap();
        crew.run(1);
        crew.run(2);
        crew.run(3);
        let got: Vec<u64> = crew.shares().iter().map(|s| **s).collect();
        assert_eq!(got, vec![2, 12]);
    }

    #[test]
    fn a_crew_of_one_share_runs_on_the_caller_and_of_none_does_nothing() {
        let mut one = Crew::new(vec![vec![0u64]], add, "t").unwrap();
        one.run(5);
        assert_eq!(one.shares()[0][0], 5);
        let mut none: Crew<Vec<u64>, u64> = Crew::new(Vec::new(), add, "t").unwrap();
        none.run(5);
        assert!(none.shares().is_empty());
    }

    #[test]
    fn dropping_a_crew_with_a_sleeping_worker_joins_it_and_frees_the_shares() {
        let token = Arc::new(());
        fn touch(_: &mut Arc<()>, _: &u64) {}
        let mut crew = Crew::new(vec![Arc::clone(&token), Arc::clone(&token)], touch, "t").unwrap();
        assert_eq!(Arc::strong_count(&token), 3);
        crew.run(1);
        // Long enough for the worker to have gone from spinning to sleeping.
        std::thread::sleep(SPIN * 20);
        drop(crew);
        assert_eq!(Arc::strong_count(&token), 1);
    }
}
