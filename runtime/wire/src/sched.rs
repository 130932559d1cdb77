//! Real-time scheduling for the process on the re-plan path. On a loaded
//! host (2 cores, 36 processes on the built-in network) a re-plan's tail is
//! the allocator waiting for a core, not its work: under `SCHED_FIFO` it
//! runs as soon as it is woken. Linux lets a process ask for it with
//! `CAP_SYS_NICE` or an `RLIMIT_RTPRIO` of at least the priority; without
//! either the request is refused and the process keeps normal scheduling
//! (and says so). The kernel's real-time throttling (by default 95% of
//! each second) keeps a runaway real-time process from starving the rest.

/// How the process is scheduled.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Scheduling {
    /// `SCHED_FIFO` at this priority.
    Fifo(u32),
    /// Normal scheduling: not asked for (None), or refused (why).
    Normal(Option<String>),
}

impl std::fmt::Display for Scheduling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Scheduling::Fifo(p) => write!(f, "SCHED_FIFO {p}"),
            Scheduling::Normal(None) => write!(f, "normal"),
            Scheduling::Normal(Some(why)) => write!(f, "normal (real-time refused: {why})"),
        }
    }
}

/// Ask for `SCHED_FIFO` at `priority` (1 to 99; 0: do not ask) for the
/// calling thread (Linux schedules threads), not passed on to the threads
/// or processes it starts (`SCHED_RESET_ON_FORK`): a UAV's state writer
/// runs at normal priority.
pub fn request_fifo(priority: u32) -> Scheduling {
    if priority == 0 {
        return Scheduling::Normal(None);
    }
    let priority = priority.min(99);
    let param = nix::libc::sched_param { sched_priority: priority as i32 };
    // SAFETY: sched_setscheduler(2) reads the parameter struct, which lives
    // on this stack frame for the call; pid 0 is this process.
    #[allow(unsafe_code)]
    let rc =
        unsafe { nix::libc::sched_setscheduler(0, nix::libc::SCHED_FIFO | nix::libc::SCHED_RESET_ON_FORK, &param) };
    if rc == 0 {
        Scheduling::Fifo(priority)
    } else {
        Scheduling::Normal(Some(nix::errno::Errno::last().desc().to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_asks_for_nothing_and_each_outcome_says_what_it_is() {
        assert_eq!(request_fifo(0), Scheduling::Normal(None));
        assert_eq!(Scheduling::Fifo(10).to_string(), "SCHED_FIFO 10");
        assert_eq!(
            Scheduling::Normal(Some("Operation not permitted".into())).to_string(),
            "normal (real-time refused: Operation not permitted)"
        );
    }
}
