//! Reading whole files with a size cap: a weight file, a card or a dataset's metadata is
//! read into memory, and a wrong path (a device such as `/dev/zero`, a huge unrelated file)
//! must fail with a clear error, never exhaust memory.

use std::io::Read;
use std::path::{Path, PathBuf};

/// The largest weight file read, bytes (the shipped ones are under 1 MiB each).
pub const MAX_WEIGHTS_BYTES: u64 = 256 << 20;
/// The largest JSON file read (cards, a dataset's `info.json` and `stats.json`, the
/// controller's settings), bytes.
pub const MAX_JSON_BYTES: u64 = 64 << 20;
/// The largest Parquet file of a dataset opened, bytes (270 pours are about 5 MiB).
pub const MAX_PARQUET_BYTES: u64 = 4 << 30;

/// Why a capped read failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FileError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: not a regular file (a device, a pipe or a folder)", path.display())]
    NotAFile { path: PathBuf },
    #[error("{}: larger than {} MiB, not a file of this kind", path.display(), limit_bytes >> 20)]
    TooLarge { path: PathBuf, limit_bytes: u64 },
}

impl FileError {
    /// The file is not there (as opposed to unreadable or unfit).
    pub fn is_not_found(&self) -> bool {
        matches!(self, FileError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound)
    }
}

/// Opens `path` if it is a regular file of at most `limit_bytes`.
pub fn open_capped(path: &Path, limit_bytes: u64) -> Result<std::fs::File, FileError> {
    let io = |source| FileError::Io { path: path.to_path_buf(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if !meta.is_file() {
        return Err(FileError::NotAFile { path: path.to_path_buf() });
    }
    if meta.len() > limit_bytes {
        return Err(FileError::TooLarge { path: path.to_path_buf(), limit_bytes });
    }
    Ok(file)
}

/// Reads a whole regular file of at most `limit_bytes` (also if it grows while read).
pub fn read_capped(path: &Path, limit_bytes: u64) -> Result<Vec<u8>, FileError> {
    let file = open_capped(path, limit_bytes)?;
    let mut bytes = Vec::new();
    file.take(limit_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|source| FileError::Io { path: path.to_path_buf(), source })?;
    if bytes.len() as u64 > limit_bytes {
        return Err(FileError::TooLarge { path: path.to_path_buf(), limit_bytes });
    }
    Ok(bytes)
}

/// [`read_capped`] as UTF-8 text.
pub fn read_text_capped(path: &Path, limit_bytes: u64) -> Result<String, FileError> {
    let bytes = read_capped(path, limit_bytes)?;
    String::from_utf8(bytes).map_err(|e| FileError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_folders_and_oversized_files_are_refused_small_files_read() {
        let dir = tempfile::tempdir().unwrap();
        let small = dir.path().join("small.json");
        std::fs::write(&small, b"{}").unwrap();
        assert_eq!(read_capped(&small, 16).unwrap(), b"{}");
        assert_eq!(read_text_capped(&small, 16).unwrap(), "{}");
        assert!(matches!(read_capped(&small, 1), Err(FileError::TooLarge { .. })));
        assert!(matches!(read_capped(dir.path(), 16), Err(FileError::NotAFile { .. })));
        if Path::new("/dev/zero").exists() {
            let err = read_capped(Path::new("/dev/zero"), MAX_JSON_BYTES).unwrap_err();
            assert!(err.to_string().contains("not a regular file"), "{err}");
        }
        let missing = read_capped(&dir.path().join("none"), 16).unwrap_err();
        assert!(missing.is_not_found(), "{missing}");
        std::fs::write(&small, [0xff, 0xfe]).unwrap();
        assert!(read_text_capped(&small, 16).is_err());
    }
}
