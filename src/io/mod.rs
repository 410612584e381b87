//! Files: datasets (joint logs, depth images, detections), CSV joint logs, and atomic writes.

pub mod atomic;
pub mod bag;
pub mod csv_log;
pub mod dataset;
pub mod depth_image;
pub mod ply;
pub mod stereo_image;
pub mod urdf;

pub use atomic::write_atomic;
pub use csv_log::{read_csv_log, CsvLog};
pub use dataset::{
    CameraRecord, Dataset, DatasetIndex, DetectionRecord, DetectionsFile, PoseRecord,
    DETECTIONS_FORMAT,
};
pub use depth_image::{read_depth, write_depth};

use std::path::{Path, PathBuf};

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
