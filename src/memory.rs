//! Estimate-before-allocate: big grids are checked against the memory this machine has free, so
//! an oversized request is a clear error instead of an abort from the allocator.

use crate::error::{Error, Result};

/// Bytes of memory available to new allocations (Linux `MemAvailable`), if it can be read.
pub fn available_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    text.lines()
        .find(|l| l.starts_with("MemAvailable:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<u64>().ok())
        .map(|kb| kb * 1024)
}

/// Fail with `TooLarge` if `need` bytes exceed what is available (with a 10 % reserve).
/// Where availability is unknown the check passes, so other platforms are not blocked.
pub fn ensure_fits(what: &str, need: u64, fix: &str) -> Result<()> {
    let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
    // A hard ceiling keeps absurd sizes (e.g. an overflowing shape) out even where meminfo is missing.
    let avail = available_bytes().unwrap_or(u64::MAX / 2);
    if need as f64 > 0.9 * avail as f64 {
        return Err(Error::TooLarge {
            what: what.to_string(),
            need_gib: gib(need),
            avail_gib: gib(avail),
            fix: fix.to_string(),
        });
    }
    Ok(())
}

/// Peak resident memory of this process so far (Linux `VmHWM`), bytes.
pub fn peak_rss_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    text.lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<u64>().ok())
        .map(|kb| kb * 1024)
}
