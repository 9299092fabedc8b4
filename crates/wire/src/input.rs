//! Reading the text files a user hands over (configurations, scenarios, dataset
//! descriptions): a size limit checked before reading, and a binary file reported with the
//! line and column of its first byte that is not UTF-8 text.

use std::path::Path;

/// Why a text file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// Opening or reading failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Larger than the limit (not read).
    #[error("{path}: {size} bytes, more than the limit of {limit} for this kind of file")]
    TooLarge {
        /// The file.
        path: String,
        /// Its size.
        size: u64,
        /// The limit.
        limit: u64,
    },
    /// Not UTF-8 text.
    #[error("{path}: line {line}, column {column}: not UTF-8 text (a binary file?)")]
    NotText {
        /// The file.
        path: String,
        /// 1-based line of the first invalid byte.
        line: usize,
        /// 1-based byte column of it.
        column: usize,
    },
}

/// Reads `path` as UTF-8 text of at most `max_bytes`.
pub fn read_text(path: &Path, max_bytes: u64) -> Result<String, InputError> {
    let shown = || path.display().to_string();
    let io = |source| InputError::Io {
        path: shown(),
        source,
    };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > max_bytes {
        return Err(InputError::TooLarge {
            path: shown(),
            size,
            limit: max_bytes,
        });
    }
    let bytes = std::fs::read(path).map_err(io)?;
    String::from_utf8(bytes).map_err(|e| {
        let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line_start = good.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        InputError::NotText {
            path: shown(),
            line: good.iter().filter(|&&b| b == b'\n').count() + 1,
            column: good.len() - line_start + 1,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_text_and_locates_the_first_binary_byte() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.toml");
        std::fs::write(&p, "x = 1\n").unwrap();
        assert_eq!(read_text(&p, 100).unwrap(), "x = 1\n");
        std::fs::write(&p, b"x = 1\nab\xffc\n").unwrap();
        let e = read_text(&p, 100).unwrap_err().to_string();
        assert!(e.contains("a.toml: line 2, column 3: not UTF-8"), "{e}");
        let e = read_text(&p, 4).unwrap_err().to_string();
        assert!(e.contains("11 bytes, more than the limit of 4"), "{e}");
        let e = read_text(&dir.path().join("none"), 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("none"), "{e}");
    }
}
