//! Files: datasets (joint logs, depth images, detections), CSV joint logs, and atomic writes.

pub mod atomic;
#[cfg(feature = "ros")]
pub mod bag;
pub mod csv_log;
pub mod dataset;
pub mod depth_image;
pub mod ply;
pub mod stereo_image;
pub mod urdf;
pub mod urdf_rewrite;

pub use atomic::write_atomic;
pub use csv_log::{read_csv_log, CsvLog};
pub use dataset::{
    CameraRecord, Dataset, DatasetIndex, DetectionRecord, DetectionsFile, PoseRecord,
    DETECTIONS_FORMAT,
};
pub use depth_image::{read_depth, write_depth};

use std::path::{Path, PathBuf};

/// `file` as a file beside `robot_file` names it: relative to that file's directory (or absolute).
pub fn beside(robot_file: &Path, file: &str) -> PathBuf {
    let f = Path::new(file);
    if f.is_absolute() {
        return f.to_path_buf();
    }
    robot_file
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .map_or_else(|| f.to_path_buf(), |d| d.join(f))
}

/// The path of `target` relative to the directory `dir` (both resolved on disk; `target` as given
/// when either cannot be), for a file that names another beside it.
pub fn relative_to(target: &Path, dir: &Path) -> PathBuf {
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let (Ok(t), Ok(d)) = (target.canonicalize(), dir.canonicalize()) else {
        // Not on disk (yet): absolute, which names the same file from anywhere.
        return std::path::absolute(target).unwrap_or_else(|_| target.to_path_buf());
    };
    let (tc, dc): (Vec<_>, Vec<_>) = (t.components().collect(), d.components().collect());
    let common = tc.iter().zip(&dc).take_while(|(a, b)| a == b).count();
    if common <= 1 {
        // Nothing shared but the root: the absolute path says more than a climb to it.
        return t;
    }
    let mut out = PathBuf::new();
    for _ in common..dc.len() {
        out.push("..");
    }
    for c in &tc[common..] {
        out.push(c);
    }
    out
}

/// A file that cannot be read, parsed or written, with the field at fault when there is one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{}: {message}", path.display(), field.as_ref().map(|f| format!(": field `{f}`")).unwrap_or_default())]
pub struct IoError {
    /// The file.
    pub path: PathBuf,
    /// The field or location in it.
    pub field: Option<String>,
    /// What is wrong and how to fix it.
    pub message: String,
}

impl IoError {
    /// An error about a whole file.
    pub fn new(path: &Path, message: String) -> IoError {
        IoError {
            path: path.to_path_buf(),
            field: None,
            message,
        }
    }

    /// An error about a field of a file.
    pub fn field(path: &Path, field: String, message: String) -> IoError {
        IoError {
            path: path.to_path_buf(),
            field: Some(field),
            message,
        }
    }
}

/// Reads and parses a JSON file; the error names the file and the field path.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, IoError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| IoError::new(path, format!("cannot read: {e}")))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        let msg = e.into_inner().to_string();
        if field == "." {
            IoError::new(path, msg)
        } else {
            IoError::field(path, field, msg)
        }
    })
}

/// Writes a value as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), IoError> {
    let mut s = serde_json::to_string_pretty(value)
        .map_err(|e| IoError::new(path, format!("cannot serialise: {e}")))?;
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

/// Text escaped for XML attributes and content (JUnit, URDF).
pub fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}
