//! Giving back the pages of a received payload once it has been read.
//!
//! A process that reads another's samples maps the pages of that process's
//! data segment as it touches them, and keeps them mapped: they count in
//! its RSS (`RssShmem`) until the process ends. A UAV that collected from
//! every sink process of a run held the pages of every sink's hand-over
//! segment it had ever read (in a 64 KiB soak, a UAV's shared memory went
//! from 23 to 116 MB while its own stayed under 75 MB), so its RSS grew
//! with the sinks it had met, not with what it carried.
//!
//! `MADV_DONTNEED` on a shared mapping drops only this process's page
//! table entries; the bytes stay in the shared-memory object, and a later
//! read maps them again with minor faults (about 18 a MiB, counted with
//! `getrusage` in the hand-over benchmark). So it is safe on a sample
//! still held, and it changes no byte that anyone reads. It costs a 4 MiB hand-over about
//! 0.5 ms (`datamule bench --only handover`, p50 1.94 and 2.05 ms with it
//! against 1.19 and 1.67 ms without, alternated in one sitting); without
//! it the 64 KiB soak's UAVs grew 1.46x beyond their payload (one run),
//! with it 1.00x to 1.06x (three runs).

use std::ffi::c_void;
use std::ptr::NonNull;
use std::sync::OnceLock;

use nix::sys::mman::{madvise, MmapAdvise};

use super::{CollectAnswer, DeliveryIn, StagedSample};

/// A received sample whose bytes lie in another process's shared memory
/// (iceoryx2 maps data segments `MAP_SHARED`).
pub trait SharedPayload {
    /// The addresses from its user header (which precedes the payload in
    /// its chunk) to its payload's end: what reading it mapped.
    fn span(&self) -> (usize, usize);
}

/// From a chunk's headers (iceoryx2's, then the user header) to the end of
/// the payload after them; a header that is not just before the payload
/// is left out (iceoryx2 lays a chunk out as header, user header,
/// payload: a sample's receipt reads the first, a UAV the second).
fn span_of<A, H>(header: &A, user_header: &H, payload: &[u8]) -> (usize, usize) {
    let p = payload.as_ptr() as usize;
    let near = |at: usize| at <= p && p - at <= std::mem::size_of::<A>() + std::mem::size_of::<H>() + 4096;
    let from = [header as *const A as usize, user_header as *const H as usize].into_iter().filter(|&a| near(a)).min();
    (from.unwrap_or(p), p + payload.len())
}

/// A hand-over batch, as the UAV receives it.
impl SharedPayload for CollectAnswer {
    fn span(&self) -> (usize, usize) {
        span_of(self.header(), self.user_header(), self.payload())
    }
}

/// A staged payload, as the UAV carries it (every UAV reads the header of
/// every sink's staged samples, to know whether one is its own).
impl SharedPayload for StagedSample {
    fn span(&self) -> (usize, usize) {
        span_of(self.header(), self.user_header(), self.payload())
    }
}

/// A delivery, as the ledger receives it.
impl SharedPayload for DeliveryIn {
    fn span(&self) -> (usize, usize) {
        span_of(self.header(), self.user_header(), self.payload())
    }
}

fn page_size() -> usize {
    static PAGE: OnceLock<usize> = OnceLock::new();
    *PAGE.get_or_init(|| {
        nix::unistd::sysconf(nix::unistd::SysconfVar::PAGE_SIZE).ok().flatten().map_or(4096, |p| p as usize)
    })
}

/// The pages that hold a byte of `[from, to)`: start and length.
fn pages_of(from: usize, to: usize, page: usize) -> Option<(usize, usize)> {
    let start = from & !(page - 1);
    let end = to.checked_add(page - 1)? & !(page - 1);
    (to > from).then(|| (start, end - start))
}

/// Unmap, from this process only, every page holding a byte of `msg`
/// (its user header and payload): it has been read (copied out, or
/// checked and dropped). The pages at either end hold neighbouring
/// samples' bytes too; unmapping them is as harmless (see the safety
/// note). Returns the bytes given back; 0 when the kernel refused (the
/// pages then simply stay mapped).
pub fn give_back_read_pages(msg: &impl SharedPayload) -> usize {
    let (from, to) = msg.span();
    give_back(from, to)
}

/// [`give_back_read_pages`] of `[from, to)`, known to lie in one shared
/// mapping.
fn give_back(from: usize, to: usize) -> usize {
    let Some((start, len)) = pages_of(from, to, page_size()) else { return 0 };
    let Some(ptr) = NonNull::new(start as *mut c_void) else { return 0 };
    // SAFETY: every page in the range holds a byte of the sample, so it
    // lies in the data segment that iceoryx2 has mapped `MAP_SHARED` from
    // a shared-memory object (a mapping is whole pages; never private or
    // anonymous memory, where `MADV_DONTNEED` would zero it): the advice
    // drops this process's page table entries only, the contents stay in
    // the object, and any later read maps the same bytes again.
    #[allow(unsafe_code)]
    let done = unsafe { madvise(ptr, len, MmapAdvise::MADV_DONTNEED) };
    done.map_or(0, |()| len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_page_holding_a_byte_of_a_range_is_given_back() {
        assert_eq!(pages_of(4096, 12288, 4096), Some((4096, 8192)));
        assert_eq!(pages_of(4095, 12287, 4096), Some((0, 12288)), "the partial end pages too");
        assert_eq!(pages_of(4097, 4098, 4096), Some((4096, 4096)), "one byte, one page");
        assert_eq!(pages_of(100, 100, 4096), None, "nothing");
        assert_eq!(pages_of(usize::MAX - 10, usize::MAX - 5, 4096), None, "no overflow");
    }

    /// Resident KiB of the mapping that starts at `addr` (`/proc/self/smaps`).
    fn rss_kb_of_mapping(addr: usize) -> u64 {
        let smaps = std::fs::read_to_string("/proc/self/smaps").unwrap();
        let mut lines = smaps.lines().skip_while(|l| {
            let start = l.split('-').next().and_then(|a| usize::from_str_radix(a, 16).ok());
            start != Some(addr)
        });
        lines.next().expect("the mapping is listed");
        let rss = lines.find(|l| l.starts_with("Rss:")).expect("its Rss line");
        rss.split_whitespace().nth(1).unwrap().parse().unwrap()
    }

    #[test]
    fn a_shared_mapping_keeps_its_bytes_and_leaves_the_rss() {
        use nix::fcntl::OFlag;
        use nix::sys::mman::{mmap, munmap, shm_open, shm_unlink, MapFlags, ProtFlags};
        use nix::sys::stat::Mode;
        use std::num::NonZeroUsize;

        let name = format!("/datamule-pages-test-{}", std::process::id());
        let fd = shm_open(name.as_str(), OFlag::O_CREAT | OFlag::O_RDWR | OFlag::O_EXCL, Mode::S_IRUSR | Mode::S_IWUSR)
            .unwrap();
        let _ = shm_unlink(name.as_str());
        let len = 64 * page_size();
        nix::unistd::ftruncate(&fd, len as i64).unwrap();
        // SAFETY: a fresh mapping of a fresh object, used only here.
        #[allow(unsafe_code)]
        let ptr = unsafe {
            mmap(
                None,
                NonZeroUsize::new(len).unwrap(),
                ProtFlags::PROT_READ | ProtFlags::PROT_WRITE,
                MapFlags::MAP_SHARED,
                &fd,
                0,
            )
        }
        .unwrap();
        // SAFETY: the mapping is `len` bytes, readable and writable.
        #[allow(unsafe_code)]
        let bytes = unsafe { std::slice::from_raw_parts_mut(ptr.as_ptr().cast::<u8>(), len) };
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = (i % 251) as u8;
        }
        let before = rss_kb_of_mapping(ptr.as_ptr() as usize);
        assert!(before >= (len / 1024) as u64, "every page was touched: {before} KiB");
        // A sample that starts inside the first page and ends inside the last.
        let addr = bytes.as_ptr() as usize;
        let given = give_back(addr + 10, addr + len - 10);
        assert_eq!(given, len);
        let after = rss_kb_of_mapping(ptr.as_ptr() as usize);
        assert_eq!(after, 0, "no page stays mapped: {after} KiB");
        assert!(bytes.iter().enumerate().all(|(i, &b)| b == (i % 251) as u8), "the bytes are unchanged");
        // SAFETY: nothing refers to the mapping any more.
        #[allow(unsafe_code)]
        unsafe { munmap(ptr, len) }.unwrap();
    }
}
