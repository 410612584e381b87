//! Output files are written whole or not at all: to a temporary name in the same directory, then
//! renamed over the target, so a run that fails halfway never leaves a half-written file.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically (same-directory temporary file, fsync, rename), creating
/// the directory it goes in if need be (`--out out/full.json` on a fresh checkout).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), super::IoError> {
    let err = |what: &str, e: std::io::Error| super::IoError::new(path, format!("{what}: {e}"));
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(|e| err("cannot create its directory", e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| err("cannot create", e))?;
        f.write_all(bytes).map_err(|e| err("cannot write", e))?;
        f.sync_all().map_err(|e| err("cannot flush", e))?;
        std::fs::rename(&tmp, path).map_err(|e| err("cannot rename into place", e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_files_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("handeye-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("a.json");
        write_atomic(&f, b"first").unwrap();
        write_atomic(&f, b"second").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
        // A target in a directory that does not exist yet: the directory is made.
        write_atomic(&dir.join("new/a.json"), b"x").unwrap();
        assert_eq!(std::fs::read(dir.join("new/a.json")).unwrap(), b"x");
        // One that cannot be made (under a file) fails and leaves nothing behind.
        assert!(write_atomic(&dir.join("a.json/b.json"), b"x").is_err());
        assert_eq!(std::fs::read(&f).unwrap(), b"second");
        std::fs::remove_dir_all(&dir).ok();
    }
}
