//! Resumable solver state. A checkpoint holds everything the next step depends on (velocity,
//! the pressure guess, the inflow perturbation state, the averaging sums and the run's
//! counters), so a resumed run is bit-identical to an uninterrupted one. Layout: magic, a
//! JSON header (fingerprint of the settings, counters, array lengths), then the f64 arrays
//! little-endian. Written to a temporary file and renamed, so a crash never leaves a torn file.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"GWCFDCK1";

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Header {
    /// Everything that determines the result; a resume must match it exactly.
    pub fingerprint: serde_json::Value,
    /// Counters of the run (step, time, phase, statistics).
    pub state: serde_json::Value,
    /// Names and lengths of the arrays that follow.
    pub arrays: Vec<(String, usize)>,
}

/// `OUT.npy` → `OUT.ckpt`.
pub fn path_for(out: &Path) -> PathBuf {
    out.with_extension("ckpt")
}

pub fn save(path: &Path, header: &Header, arrays: &[&[f64]]) -> Result<()> {
    let tmp = path.with_extension("ckpt.tmp");
    let io = |e| Error::io(&tmp, e);
    {
        let file = std::fs::File::create(&tmp).map_err(io)?;
        let mut w = BufWriter::with_capacity(1 << 20, file);
        let json = serde_json::to_vec(header).expect("checkpoint header serializes");
        w.write_all(MAGIC).map_err(io)?;
        w.write_all(&(json.len() as u64).to_le_bytes())
            .map_err(io)?;
        w.write_all(&json).map_err(io)?;
        for a in arrays {
            let mut buf = Vec::with_capacity(a.len() * 8);
            for v in a.iter() {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            w.write_all(&buf).map_err(io)?;
        }
        w.flush().map_err(io)?;
        w.get_ref().sync_all().map_err(io)?;
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

pub fn load(path: &Path) -> Result<(Header, Vec<Vec<f64>>)> {
    let bad = |problem: &str| {
        Error::bad_file(
            path,
            problem.to_string(),
            "delete the checkpoint and run again without --resume",
        )
    };
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic)
        .map_err(|_| bad("is too short to be a checkpoint"))?;
    if &magic != MAGIC {
        return Err(bad("is not a geowind CFD checkpoint"));
    }
    let mut len = [0u8; 8];
    r.read_exact(&mut len).map_err(|_| bad("is truncated"))?;
    let len = u64::from_le_bytes(len) as usize;
    if len > 1 << 30 {
        return Err(bad("has a corrupt header length"));
    }
    let mut json = vec![0u8; len];
    r.read_exact(&mut json).map_err(|_| bad("is truncated"))?;
    let header: Header = serde_json::from_slice(&json).map_err(|_| bad("has a corrupt header"))?;
    let mut arrays = Vec::with_capacity(header.arrays.len());
    for (_, n) in &header.arrays {
        let mut bytes = vec![0u8; n * 8];
        r.read_exact(&mut bytes).map_err(|_| bad("is truncated"))?;
        arrays.push(
            bytes
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
                .collect(),
        );
    }
    Ok((header, arrays))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.ckpt");
        let h = Header {
            fingerprint: serde_json::json!({"nx": 3}),
            state: serde_json::json!({"step": 7}),
            arrays: vec![("a".into(), 3), ("b".into(), 1)],
        };
        save(&p, &h, &[&[1.0, -2.5, f64::MIN_POSITIVE], &[3.0]]).unwrap();
        let (h2, a) = load(&p).unwrap();
        assert_eq!(h, h2);
        assert_eq!(a, vec![vec![1.0, -2.5, f64::MIN_POSITIVE], vec![3.0]]);
        assert!(!p.with_extension("ckpt.tmp").exists());
    }
}
