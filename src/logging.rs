//! Where the libraries' `tracing` events go: standard error, one line per
//! event, no colours. The supervisor's children write theirs into their
//! log files through it (the supervisor captures their output line by
//! line), so a child's line carries the time; on the terminal the time
//! is left out. `RUST_LOG` sets the level (default `info`).

use tracing_subscriber::EnvFilter;

/// Install the subscriber; `with_time`: prefix each line with the time.
pub fn init(with_time: bool) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .with_target(false);
    let _ = if with_time { builder.try_init() } else { builder.without_time().try_init() };
}
