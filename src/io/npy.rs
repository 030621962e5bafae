//! `.npy` reading and writing on top of `npyz`, with the checks users need: dtype, rank, order
//! (C and Fortran), emptiness, and messages that name the file.

use crate::error::{Error, Result};
use npyz::{DType, Order, TypeChar};
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

/// Element type of a loaded array, as numpy names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    F16,
    F32,
    F64,
    U8,
    Bool,
    Other,
}

/// An n-d array read from disk, always converted to C order.
#[derive(Debug, Clone)]
pub struct Array<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

/// What the header of an `.npy` file says, read without loading the data.
#[derive(Debug, Clone)]
pub struct Header {
    pub descr: String,
    pub kind: Kind,
    pub shape: Vec<usize>,
    pub fortran_order: bool,
}

fn open_npy(path: &Path) -> Result<npyz::NpyFile<BufReader<File>>> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    npyz::NpyFile::new(BufReader::new(file)).map_err(|e| {
        Error::bad_file(
            path,
            format!("not a readable .npy file ({e})"),
            "write it with numpy.save(); .npz archives, pickles and text files are not accepted",
        )
    })
}

fn kind_of(dtype: &DType) -> (Kind, String) {
    match dtype {
        DType::Plain(ts) => {
            let k = match (ts.type_char(), ts.size_field()) {
                (TypeChar::Float, 2) => Kind::F16,
                (TypeChar::Float, 4) => Kind::F32,
                (TypeChar::Float, 8) => Kind::F64,
                (TypeChar::Uint, 1) => Kind::U8,
                (TypeChar::Bool, _) => Kind::Bool,
                _ => Kind::Other,
            };
            (k, ts.to_string())
        }
        other => (Kind::Other, other.descr()),
    }
}

/// Read only the header.
pub fn read_header(path: &Path) -> Result<Header> {
    let npy = open_npy(path)?;
    Ok(header_of(&npy))
}

fn header_of<R: std::io::Read>(npy: &npyz::NpyFile<R>) -> Header {
    let (kind, descr) = kind_of(&npy.dtype());
    Header {
        descr,
        kind,
        shape: npy.shape().iter().map(|&s| s as usize).collect(),
        fortran_order: npy.order() == Order::Fortran,
    }
}

/// Permute Fortran-order data (first index fastest) into C order (last index fastest).
fn fortran_to_c<T: Copy + Default>(shape: &[usize], f: Vec<T>) -> Vec<T> {
    if shape.len() <= 1 {
        return f;
    }
    let n: usize = shape.iter().product();
    let mut out = vec![T::default(); n];
    // C strides of the output.
    let mut cstride = vec![1usize; shape.len()];
    for d in (0..shape.len() - 1).rev() {
        cstride[d] = cstride[d + 1] * shape[d + 1];
    }
    let mut idx = vec![0usize; shape.len()];
    for &v in f.iter() {
        let c: usize = idx.iter().zip(&cstride).map(|(a, b)| a * b).sum();
        out[c] = v;
        // Increment the Fortran multi-index: first axis fastest.
        for d in 0..shape.len() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    out
}

fn check_rank(path: &Path, h: &Header, ranks: &[usize], what: &str) -> Result<()> {
    if !ranks.contains(&h.shape.len()) {
        return Err(Error::bad_file(
            path,
            format!(
                "has {} dimensions (shape {:?}); {what} needs {}",
                h.shape.len(),
                h.shape,
                ranks
                    .iter()
                    .map(|r| r.to_string())
                    .collect::<Vec<_>>()
                    .join(" or ")
            ),
            format!("save an array of the right shape for {what}"),
        ));
    }
    if h.shape.contains(&0) {
        return Err(Error::bad_file(
            path,
            format!("is empty (shape {:?})", h.shape),
            "give an array with at least one cell along every axis",
        ));
    }
    Ok(())
}

/// Read a floating-point array (f32 or f64, converted to f64) of one of the given ranks.
pub fn read_float(path: &Path, ranks: &[usize], what: &str) -> Result<Array<f64>> {
    let npy = open_npy(path)?;
    let h = header_of(&npy);
    check_rank(path, &h, ranks, what)?;
    let read_err = |e: std::io::Error| {
        Error::bad_file(
            path,
            format!("data could not be read ({e}); the file may be truncated"),
            "save the array again with numpy.save()",
        )
    };
    let data: Vec<f64> = match h.kind {
        Kind::F64 => npy.into_vec::<f64>().map_err(read_err)?,
        Kind::F32 => npy
            .into_vec::<f32>()
            .map_err(read_err)?
            .into_iter()
            .map(f64::from)
            .collect(),
        // Half precision: compact reference fields (e.g. the CI city's committed CFD).
        Kind::F16 => npy
            .into_vec::<half::f16>()
            .map_err(read_err)?
            .into_iter()
            .map(f64::from)
            .collect(),
        _ => {
            return Err(Error::bad_file(
                path,
                format!(
                    "has dtype {} but {what} must be float16, float32 or float64",
                    h.descr
                ),
                "convert it with array.astype(numpy.float32) before saving",
            ));
        }
    };
    let data = if h.fortran_order {
        fortran_to_c(&h.shape, data)
    } else {
        data
    };
    Ok(Array {
        shape: h.shape,
        data,
    })
}

/// Read a vector field `(nz, ny, nx, 3)` of (u east, v north, w up), converted to f64.
/// `what` names the field in messages, e.g. "a wind field".
pub fn read_vector_field(path: &Path, what: &str) -> Result<Array<f64>> {
    let arr = read_float(path, &[4], &format!("{what} (nz, ny, nx, 3)"))?;
    if arr.shape[3] != 3 {
        return Err(Error::bad_file(
            path,
            format!(
                "has shape {:?}; {what} needs 3 components in the last axis",
                arr.shape
            ),
            "save the field as an (nz, ny, nx, 3) array of (u east, v north, w up)",
        ));
    }
    Ok(arr)
}

/// Read a boolean or uint8 mask array of one of the given ranks (nonzero = true).
pub fn read_mask(path: &Path, ranks: &[usize], what: &str) -> Result<Array<u8>> {
    let npy = open_npy(path)?;
    let h = header_of(&npy);
    check_rank(path, &h, ranks, what)?;
    let read_err = |e: std::io::Error| {
        Error::bad_file(
            path,
            format!("data could not be read ({e}); the file may be truncated"),
            "save the array again with numpy.save()",
        )
    };
    let data: Vec<u8> = match h.kind {
        Kind::U8 => npy.into_vec::<u8>().map_err(read_err)?,
        Kind::Bool => npy
            .into_vec::<bool>()
            .map_err(read_err)?
            .into_iter()
            .map(u8::from)
            .collect(),
        _ => {
            return Err(Error::bad_file(
                path,
                format!("has dtype {} but {what} must be bool or uint8", h.descr),
                "convert it with array.astype(numpy.uint8) before saving",
            ));
        }
    };
    let data = if h.fortran_order {
        fortran_to_c(&h.shape, data)
    } else {
        data
    };
    Ok(Array {
        shape: h.shape,
        data: data.into_iter().map(|v| u8::from(v != 0)).collect(),
    })
}

fn create(path: &Path) -> Result<BufWriter<File>> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    Ok(BufWriter::with_capacity(
        1 << 20,
        File::create(path).map_err(|e| Error::io(path, e))?,
    ))
}

/// Element types geowind writes. Writing is done here rather than through npyz's per-element
/// serializer because feature volumes reach hundreds of MB and are written in bulk.
pub trait Element: Copy {
    const DESCR: &'static str;
    const SIZE: usize;
    fn put_le(self, out: &mut [u8]);
}

impl Element for f32 {
    const DESCR: &'static str = "<f4";
    const SIZE: usize = 4;
    fn put_le(self, out: &mut [u8]) {
        out.copy_from_slice(&self.to_le_bytes());
    }
}

impl Element for f64 {
    const DESCR: &'static str = "<f8";
    const SIZE: usize = 8;
    fn put_le(self, out: &mut [u8]) {
        out.copy_from_slice(&self.to_le_bytes());
    }
}

impl Element for u8 {
    const DESCR: &'static str = "|u1";
    const SIZE: usize = 1;
    fn put_le(self, out: &mut [u8]) {
        out[0] = self;
    }
}

/// The version 1.0 header for a C-order array (numpy format spec: magic, version, u16 header
/// length, a Python dict literal padded with spaces so the data starts on a 64-byte boundary).
fn header_bytes(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {dims}, }}");
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    dict.push('\n');
    let mut h = b"\x93NUMPY\x01\x00".to_vec();
    h.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h
}

/// Write a C-order array.
pub fn write<T: Element>(path: &Path, shape: &[usize], data: &[T]) -> Result<()> {
    assert_eq!(
        shape.iter().product::<usize>(),
        data.len(),
        "shape and data disagree"
    );
    let mut w = create(path)?;
    let io = |e| Error::io(path, e);
    w.write_all(&header_bytes(T::DESCR, shape)).map_err(io)?;
    let mut buf = vec![0u8; 1 << 16];
    for chunk in data.chunks(buf.len() / T::SIZE) {
        let bytes = &mut buf[..chunk.len() * T::SIZE];
        for (v, out) in chunk.iter().zip(bytes.chunks_exact_mut(T::SIZE)) {
            v.put_le(out);
        }
        w.write_all(bytes).map_err(io)?;
    }
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_permutation_matches_c() {
        // A 2x3 array [[0,1,2],[3,4,5]] stored in Fortran order is 0,3,1,4,2,5.
        let f = vec![0, 3, 1, 4, 2, 5];
        assert_eq!(fortran_to_c(&[2, 3], f), vec![0, 1, 2, 3, 4, 5]);
    }

    #[test]
    fn header_is_aligned() {
        for shape in [vec![3], vec![2, 3], vec![100, 300, 300, 17]] {
            let h = header_bytes("<f4", &shape);
            assert_eq!(h.len() % 64, 0);
            assert_eq!(*h.last().unwrap(), b'\n');
        }
    }

    #[test]
    fn roundtrip_f32() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let data: Vec<f32> = (0..24).map(|v| v as f32 * 0.5).collect();
        write(&p, &[2, 3, 4], &data).unwrap();
        let a = read_float(&p, &[3], "test").unwrap();
        assert_eq!(a.shape, vec![2, 3, 4]);
        assert_eq!(a.data[23], 11.5);
    }
}
