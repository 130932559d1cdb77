//! Where benchmark threads run, and their CPU time.

/// Cores of the two sides of a hop or bulk ping-pong: apart, as a run's
/// processes mostly are (an idle core must be woken, ~40 us here), pinned so
/// that every trial measures the same thing.
pub(crate) const CROSS_CORE: (usize, usize) = (0, 1);

/// Run the calling thread on `core` only (if it exists).
pub(crate) fn pin(core: usize) {
    let mut set = nix::sched::CpuSet::new();
    if set.set(core).is_ok() {
        let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
    }
}

/// `f` run on `core`, in a thread of its own: the pinning does not stick
/// to the caller (a pinned main thread would see one core, and place every
/// later part on it).
pub(crate) fn on_core<T: Send>(core: usize, f: impl FnOnce() -> T + Send) -> T {
    std::thread::scope(|s| {
        s.spawn(|| {
            pin(core);
            f()
        })
        .join()
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    })
}

pub(crate) fn thread_cpu_ns() -> f64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID)
        .map_or(0.0, |t| t.tv_sec() as f64 * 1e9 + t.tv_nsec() as f64)
}
