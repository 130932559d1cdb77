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

/// Make every shared-memory entry of the domain the user's alone (mode
/// 0600): iceoryx2 0.10 creates the domain's node-management segment
/// (`<prefix>..._node.0_10_0.global_mgmt`) mode 0666, whatever the umask,
/// and another user who truncated it made every later node creation of
/// the run hang. Returns how many entries it changed.
pub fn make_private(prefix: &str) -> usize {
    use std::os::unix::fs::PermissionsExt;
    shm_entries(prefix)
        .into_iter()
        .filter(|p| std::fs::metadata(p).is_ok_and(|m| m.permissions().mode() & 0o077 != 0))
        .filter(|p| std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o600)).is_ok())
        .count()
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
