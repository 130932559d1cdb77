//! A run's iceoryx2 domain: its fresh prefix, and removing what is left of
//! it once every process of the run is gone.

use std::path::PathBuf;

use datamule_wire::clock::wall_ns;

/// A new iceoryx2 prefix, unique on this host.
pub fn fresh_prefix() -> String {
    let n = wall_ns() ^ ((std::process::id() as u64) << 32);
    format!("dm{:012x}_", n & 0xffff_ffff_ffff)
}

/// Shared-memory entries of a run's iceoryx2 domain (its prefix).
pub fn shm_entries(prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

/// Remove what is left of a run's domain once every process of it is gone:
/// iceoryx2 keeps a per-domain management segment (its node counter) by
/// design, and the prefix is this run's alone. Returns how many entries
/// were removed.
pub fn remove_shm(prefix: &str) -> usize {
    shm_entries(prefix).into_iter().filter(|p| std::fs::remove_file(p).is_ok()).count()
}

/// Clean a finished run's domain: dead nodes' resources, then everything
/// under its prefix. Returns how many entries the second step removed.
pub fn clean(config: &iceoryx2::config::Config, prefix: &str) -> usize {
    datamule_wire::ipc::remove_dead_nodes(config);
    remove_shm(prefix)
}
