//! One error type for the whole crate. Every variant says what is wrong, where (file or flag),
//! and how to fix it, because users see these messages directly.

use std::path::{Path, PathBuf};

pub type Result<T> = std::result::Result<T, Error>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file the user gave us is unreadable or has the wrong content.
    #[error("{}: {problem}\n  fix: {fix}", path.display())]
    BadFile {
        path: PathBuf,
        problem: String,
        fix: String,
    },
    /// A command-line value is malformed or out of range.
    #[error("{flag}: {problem}\n  fix: {fix}")]
    BadArg {
        flag: String,
        problem: String,
        fix: String,
    },
    /// The operating system refused a read or write.
    #[error("{}: {source}{}", path.display(), io_fix(.source))]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A numerical method failed (no convergence, no feasible path). Never dressed up as a result.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The request is valid but would not fit in this machine's memory.
    #[error(
        "{what} needs about {need_gib:.2} GiB but only {avail_gib:.2} GiB is available\n  fix: {fix}"
    )]
    TooLarge {
        what: String,
        need_gib: f64,
        avail_gib: f64,
        fix: String,
    },
}

impl Error {
    pub fn bad_file(path: &Path, problem: impl Into<String>, fix: impl Into<String>) -> Self {
        Error::BadFile {
            path: path.to_path_buf(),
            problem: problem.into(),
            fix: fix.into(),
        }
    }

    pub fn bad_arg(flag: &str, problem: impl Into<String>, fix: impl Into<String>) -> Self {
        Error::BadArg {
            flag: flag.to_string(),
            problem: problem.into(),
            fix: fix.into(),
        }
    }

    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// The fix line of an I/O error whose cause the user can act on, else nothing.
fn io_fix(e: &std::io::Error) -> &'static str {
    use std::io::ErrorKind;
    match e.kind() {
        ErrorKind::NotFound => {
            "\n  fix: check the path (a relative path starts at the current directory)"
        }
        ErrorKind::PermissionDenied => "\n  fix: check the file's and its folder's permissions",
        ErrorKind::StorageFull => "\n  fix: free disk space or write to another disk",
        _ => "",
    }
}

/// A number as a message shows it: plain in the everyday range, in exponent form when tiny or
/// huge (Rust's `{}` writes 1e-300 with three hundred zeros).
pub fn show_number(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-4..1e9).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn numbers_read_plainly_or_in_exponent_form() {
        assert_eq!(super::show_number(0.0), "0");
        assert_eq!(super::show_number(-4.0), "-4");
        assert_eq!(super::show_number(1520.5), "1520.5");
        assert_eq!(super::show_number(1e-300), "1e-300");
        assert_eq!(super::show_number(1e30), "1e30");
        assert_eq!(super::show_number(f64::NAN), "NaN");
    }

    #[test]
    fn a_missing_file_says_to_check_the_path_and_other_io_errors_add_nothing() {
        use std::io::{Error as IoError, ErrorKind};
        let p = std::path::Path::new("city.npy");
        let missing = super::Error::io(p, IoError::from(ErrorKind::NotFound)).to_string();
        assert!(missing.starts_with("city.npy: "), "{missing}");
        assert!(missing.contains("\n  fix: check the path"), "{missing}");
        let other = super::Error::io(p, IoError::other("disk on fire")).to_string();
        assert_eq!(other, "city.npy: disk on fire");
    }
}
