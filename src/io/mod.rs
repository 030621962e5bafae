//! File formats geowind reads and writes: numpy `.npy` arrays and their JSON sidecars.

pub mod npy;
pub mod sidecar;

use crate::error::{Error, Result};
use std::path::Path;

/// Write a file under a temporary name beside it, then rename, so a reader never sees it half
/// written (an interrupted run leaves the old version or none).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
