//! What the supervisor shows a person watching a run: the children's
//! output as it comes, a progress line about once a second, and notes.
//! The library prints nothing itself; the CLI implements [`Console`].

/// The state of a run, for its progress line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub draining: bool,
    pub round: u32,
    /// Scenario time, minutes.
    pub now_min: f64,
    /// Rows in the ledger.
    pub delivered: u64,
    pub restarts: u32,
}

/// Where a run's console output goes. Called from the supervisor's thread
/// and (for child lines) from the threads that read the children's output.
pub trait Console: Send + Sync {
    /// A line a child printed (stdout or stderr), as it came.
    fn child_line(&self, _child: &str, _incarnation: u32, _line: &str) {}
    /// About once a second while the run goes on.
    fn progress(&self, _p: &Progress) {}
    /// Something worth a line that is not an error.
    fn note(&self, _text: &str) {}
}
