//! Where the libraries' `tracing` events go: standard error, one line per
//! event, no colours. The supervisor's children write theirs into their
//! log files through it (the supervisor captures their output line by
//! line), so a child's line carries the time; on the terminal the time
//! is left out. `RUST_LOG` sets the level (default `info`): a level, or
//! `target=level` pairs separated by commas (`info,datamule_uavs=debug`);
//! one it cannot read leaves the default. (Targets, not `EnvFilter`: span
//! and field filters are not needed, and `EnvFilter` brings a regex
//! engine into every build.)

use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// Install the subscriber; `with_time`: prefix each line with the time.
pub fn init(with_time: bool) {
    let filter = std::env::var("RUST_LOG")
        .ok()
        .and_then(|v| v.parse::<Targets>().ok())
        .unwrap_or_else(|| Targets::new().with_default(LevelFilter::INFO));
    let layer = tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_ansi(false).with_target(false);
    let registry = tracing_subscriber::registry().with(filter);
    let _ = if with_time { registry.with(layer).try_init() } else { registry.with(layer.without_time()).try_init() };
}
