//! The UAV's saved state, written off its loop.
//!
//! Saving replaces `state/uav-<u>.json` by a rename, and under a run's disk
//! load (the sinks' and the ledger's SQLite logs) that rename waits for the
//! file system: at 1,000 sinks and 50 UAVs a save took 47 ms at the median
//! and up to 0.8 s, and the UAV neither read its assignments nor flew
//! meanwhile. The loop now only hands the newest state to a writer thread;
//! a state not yet written when a newer one comes is skipped (only the
//! newest matters: a restarted UAV resumes from it). Dropping the saver
//! writes the last state before it returns, so a UAV that stops writes
//! what it stopped with; a killed one may lose its last few saves, as it
//! could lose the one it was writing before.

use std::path::PathBuf;
use std::sync::Arc;
use std::thread::JoinHandle;

use parking_lot::{Condvar, Mutex};

use datamule_wire::files::uav::UavSaved;

#[derive(Debug, Default)]
struct Slot {
    next: Option<UavSaved>,
    stop: bool,
}

#[derive(Debug, Default)]
struct Shared {
    slot: Mutex<Slot>,
    posted: Condvar,
}

/// A writer thread for one UAV's state file.
#[derive(Debug)]
pub struct Saver {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Saver {
    /// Start the writer of `path`.
    pub fn spawn(path: PathBuf) -> Saver {
        let shared = Arc::new(Shared::default());
        let theirs = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("uav-saver".into())
            .spawn(move || write_loop(&theirs, &path))
            .map_err(|e| tracing::warn!("cannot start the state writer ({e}); the state is not saved"))
            .ok();
        Saver { shared, thread }
    }

    /// Write `state` soon (replacing a state not yet written).
    pub fn post(&self, state: UavSaved) {
        self.shared.slot.lock().next = Some(state);
        self.shared.posted.notify_one();
    }
}

impl Drop for Saver {
    /// Write what was posted last, then stop the writer.
    fn drop(&mut self) {
        self.shared.slot.lock().stop = true;
        self.shared.posted.notify_one();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn write_loop(shared: &Shared, path: &std::path::Path) {
    loop {
        let state = {
            let mut slot = shared.slot.lock();
            while slot.next.is_none() && !slot.stop {
                shared.posted.wait(&mut slot);
            }
            match slot.next.take() {
                Some(s) => s,
                None => return,
            }
        };
        if let Err(e) = state.write(path) {
            tracing::warn!("cannot save state: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use datamule_wire::files::uav::CarriedReading;
    use datamule_wire::rundir::read_json;

    #[test]
    fn the_last_state_posted_is_on_disk_once_the_saver_is_dropped() {
        let dir = std::env::temp_dir().join(format!("datamule-saver-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("uav-0.json");
        let saver = Saver::spawn(path.clone());
        for k in 0..100u64 {
            saver.post(UavSaved {
                delivered: k,
                carried: vec![CarriedReading { sink: 1, seq: k, bytes: 256 }],
                ..UavSaved::default()
            });
        }
        drop(saver);
        let on_disk: UavSaved = read_json(&path).unwrap();
        assert_eq!(on_disk.delivered, 99);
        assert_eq!(on_disk.carried, vec![CarriedReading { sink: 1, seq: 99, bytes: 256 }]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
