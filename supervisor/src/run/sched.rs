//! The supervisor's own scheduling (`realtime.supervisor_priority`), kept away from the
//! children's.
//!
//! The supervisor watches; it must not take a core from plant-proc or controller-proc when
//! they need it. When asked, its watch loop (the main thread, and the threads it starts later)
//! is lowered to SCHED_IDLE (`idle`), or nice 19 (`nice19`, also where SCHED_IDLE is refused),
//! and, where the machine has more cores than the children are pinned to, kept off theirs.
//! `normal` changes nothing. The default, `auto`, is `idle` in real time unless a child spins,
//! and `normal` where one spins or in lockstep (whose children never wait for a clock): a
//! lowered supervisor starves (and the plant loses its heartbeat) where the children keep every
//! core busy, and leaves them alone where they sleep between ticks (measured: docs/performance.md,
//! "The supervisor's priority, measured").
//! Where it stays able to preempt a child in real time, it works only in each tick's window
//! ([`slicing`](super::slicing)).
//!
//! The children must not inherit this: a process forked by a SCHED_IDLE or nice-19 thread
//! starts so, and an unprivileged one cannot leave it (sched(7): leaving SCHED_IDLE or lowering
//! the nice value needs RLIMIT_NICE or CAP_SYS_NICE; SCHED_RESET_ON_FORK resets only real-time
//! policies and negative nice values). So every child is spawned by a [`Spawner`] thread that
//! is started before the lowering and keeps the supervisor's original policy, nice and
//! affinity; the children then set up their own (pinning, SCHED_FIFO) as before.

use std::sync::mpsc;

use serde::Serialize;
use tsm_core::WaitKind;
use tsm_model::scenario::{RunMode, SupervisorPriority};

/// The name of a scheduling policy.
pub fn policy_name(policy: i32) -> &'static str {
    match policy {
        libc::SCHED_OTHER => "other",
        libc::SCHED_FIFO => "fifo",
        libc::SCHED_RR => "rr",
        libc::SCHED_BATCH => "batch",
        libc::SCHED_IDLE => "idle",
        6 => "deadline",
        _ => "unknown",
    }
}

/// A thread's policy and nice value, read back from the kernel (`tid` 0: the calling thread).
pub fn read_back(tid: i32) -> Option<(i32, i32)> {
    // SAFETY: plain syscalls on a thread id.
    let policy = unsafe { libc::sched_getscheduler(tid) };
    if policy < 0 {
        return None;
    }
    // getpriority returns the nice value, and -1 both as a value and as the error: clear errno.
    // SAFETY: errno is thread-local.
    unsafe { *libc::__errno_location() = 0 };
    // SAFETY: plain syscall; on Linux PRIO_PROCESS names a thread.
    let nice = unsafe { libc::getpriority(libc::PRIO_PROCESS, tid as libc::id_t) };
    // SAFETY: errno is thread-local.
    if nice == -1 && unsafe { *libc::__errno_location() } != 0 {
        return None;
    }
    Some((policy & !libc::SCHED_RESET_ON_FORK, nice))
}

/// What summary.json says of the supervisor's scheduling.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct SupervisorSched {
    /// `auto`, `idle`, `nice19` or `normal`, as configured (what `auto` became is in `policy`
    /// and `notes`).
    pub requested: String,
    /// The watch loop's policy, read back with sched_getscheduler (`idle`, `other`, ...).
    pub policy: String,
    /// Its nice value, read back with getpriority.
    pub nice: i32,
    /// The cores it may run on, read back with sched_getaffinity.
    pub cpus: Vec<usize>,
    /// What was asked and not granted, or why the affinity was left alone.
    pub notes: Vec<String>,
}

fn last_error() -> std::io::Error {
    std::io::Error::last_os_error()
}

fn set_nice(nice: i32) -> std::io::Result<()> {
    // SAFETY: plain syscall on the calling thread.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } == 0 {
        Ok(())
    } else {
        Err(last_error())
    }
}

fn affinity() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; pid 0 is the calling thread.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect()
}

/// How the children run, for `auto`: the run mode and the plant's and controller's waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChildLoops {
    /// Lockstep or real time.
    pub mode: RunMode,
    /// plant-proc's wait.
    pub plant: WaitKind,
    /// The controller's wait.
    pub controller: WaitKind,
}

/// Lowers the calling thread (the watch loop) as `requested` asks (`auto` resolved against
/// `children`) and, unless that is `normal`, moves it off `child_cores` where other cores are
/// left; returns what took effect, read back.
pub fn lower(requested: SupervisorPriority, children: ChildLoops, child_cores: &[usize]) -> SupervisorSched {
    let mut notes = Vec::new();
    let ChildLoops { mode, plant, controller } = children;
    let priority = requested.effective(mode, plant, controller);
    if requested == SupervisorPriority::Auto {
        notes.push(format!(
            "auto: {} ({}, plant {}, controller {})",
            priority.as_str(),
            mode.as_str(),
            plant.as_str(),
            controller.as_str()
        ));
    }
    match priority {
        SupervisorPriority::Auto => unreachable!("`effective` resolves auto"),
        SupervisorPriority::Normal => {}
        SupervisorPriority::Nice19 => {
            if let Err(e) = set_nice(19) {
                notes.push(format!("nice 19 not granted ({e})"));
            }
        }
        SupervisorPriority::Idle => {
            let param = libc::sched_param { sched_priority: 0 };
            // SAFETY: valid sched_param; pid 0 is the calling thread.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } != 0 {
                notes.push(format!("SCHED_IDLE not granted ({}); nice 19 instead", last_error()));
                if let Err(e) = set_nice(19) {
                    notes.push(format!("nice 19 not granted ({e})"));
                }
            }
        }
    }
    if priority != SupervisorPriority::Normal {
        let allowed = affinity();
        let rest: Vec<usize> = allowed.iter().copied().filter(|c| !child_cores.contains(c)).collect();
        if rest.is_empty() || rest.len() == allowed.len() {
            notes.push(format!(
                "affinity left alone: {} core(s) allowed, the children pinned to {:?}",
                allowed.len(),
                child_cores
            ));
        } else {
            // SAFETY: a zeroed cpu_set_t is a valid empty set; the cores are below CPU_SETSIZE.
            let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
            for &c in &rest {
                unsafe { libc::CPU_SET(c, &mut set) };
            }
            // SAFETY: valid set; pid 0 is the calling thread.
            if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) } != 0 {
                notes.push(format!("could not move off the children's cores ({})", last_error()));
            }
        }
    }
    let (policy, nice) = read_back(0).unwrap_or((-1, 0));
    SupervisorSched {
        requested: requested.as_str().into(),
        policy: policy_name(policy).into(),
        nice,
        cpus: affinity(),
        notes,
    }
}

type Job = Box<dyn FnOnce() + Send>;

/// A thread that spawns the children with the supervisor's original scheduling, however low
/// the watch loop has gone since (see the module's text).
pub struct Spawner {
    jobs: Option<mpsc::Sender<Job>>,
}

impl Spawner {
    /// Starts the thread (call before [`lower`]). Without it (the thread could not be made),
    /// jobs run on the caller.
    pub fn start() -> Self {
        let (tx, rx) = mpsc::channel::<Job>();
        let started = std::thread::Builder::new().name("spawner".into()).spawn(move || {
            // The children are this thread's, so the kernel would prefer it for their SIGCHLD,
            // which must interrupt the watch loop's wait instead: block it here (the children
            // start with an empty signal mask; std's spawn resets it).
            // SAFETY: a valid, initialised sigset; pthread_sigmask only changes this thread.
            unsafe {
                let mut set: libc::sigset_t = std::mem::zeroed();
                libc::sigemptyset(&mut set);
                libc::sigaddset(&mut set, libc::SIGCHLD);
                libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
            }
            while let Ok(job) = rx.recv() {
                job();
            }
        });
        Self { jobs: started.ok().map(|_| tx) }
    }

    /// Runs `f` on the spawner thread (on the caller where there is none) and returns its
    /// result.
    pub fn run<R: Send + 'static>(&self, f: impl FnOnce() -> R + Send + 'static) -> R {
        let (tx, rx) = mpsc::channel();
        let job: Job = Box::new(move || {
            let _ = tx.send(f());
        });
        match &self.jobs {
            Some(jobs) => {
                if let Err(mpsc::SendError(job)) = jobs.send(job) {
                    job();
                }
            }
            None => job(),
        }
        rx.recv().expect("the spawn job ran and sent its result")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn realtime(plant: WaitKind, controller: WaitKind) -> ChildLoops {
        ChildLoops { mode: RunMode::Realtime, plant, controller }
    }

    /// `auto` is idle beside children that sleep between ticks and normal beside a spinning
    /// one or in lockstep, as read back from the kernel; summary.json keeps `auto` as the
    /// request.
    #[test]
    fn auto_is_idle_unless_a_child_spins() {
        let auto = |w| std::thread::spawn(move || lower(SupervisorPriority::Auto, w, &[])).join().unwrap();
        let low = auto(realtime(WaitKind::Hybrid, WaitKind::Sleep));
        assert_eq!((low.requested.as_str(), low.policy.as_str()), ("auto", "idle"), "{low:?}");
        assert!(low.notes.iter().any(|n| n.starts_with("auto: idle")), "{low:?}");
        let here = read_back(0).unwrap();
        let normal = auto(realtime(WaitKind::Hybrid, WaitKind::Spin));
        assert_eq!((normal.requested.as_str(), normal.policy.as_str()), ("auto", policy_name(here.0)), "{normal:?}");
        assert_eq!(normal.nice, here.1, "{normal:?}");
        assert!(normal.notes.iter().any(|n| n.starts_with("auto: normal")), "{normal:?}");
        let lockstep = auto(ChildLoops { mode: RunMode::Lockstep, ..realtime(WaitKind::Hybrid, WaitKind::Hybrid) });
        assert_eq!(lockstep.policy, policy_name(here.0), "{lockstep:?}");
    }

    #[test]
    fn a_thread_lowered_to_idle_reads_back_idle_and_the_spawner_keeps_its_policy() {
        let spawner = Spawner::start();
        let reported =
            std::thread::spawn(|| lower(SupervisorPriority::Idle, realtime(WaitKind::Spin, WaitKind::Spin), &[]))
                .join()
                .unwrap();
        // The lowered thread reported what the kernel says of it; this thread and the
        // spawner were left alone.
        assert_eq!(reported.policy, "idle", "{reported:?}");
        let here = read_back(0).unwrap();
        assert_ne!(policy_name(here.0), "idle");
        let there = spawner.run(|| read_back(0).unwrap());
        assert_eq!(there, here, "the spawner keeps the policy it started with");
    }

    #[test]
    fn nice19_reads_back_19() {
        let reported =
            std::thread::spawn(|| lower(SupervisorPriority::Nice19, realtime(WaitKind::Spin, WaitKind::Spin), &[]))
                .join()
                .unwrap();
        assert_eq!((reported.policy.as_str(), reported.nice), ("other", 19), "{reported:?}");
    }
}
