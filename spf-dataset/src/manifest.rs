use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};

/// Format tag written into every manifest.
pub const MANIFEST_FORMAT: &str = "spf-dataset/1";

/// One sample of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleEntry {
    /// File, relative to the dataset folder.
    pub file: String,
    /// Image stamp, ns.
    pub stamp_ns: i64,
    /// Whether the sample carries a segmentation label.
    pub has_seg_label: bool,
    /// Whether the sample carries ground truth.
    pub has_ground_truth: bool,
    /// Fraction of pixels with a valid range label.
    pub label_coverage: f64,
}

/// `manifest.json` of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: String,
    /// Source recording.
    pub recording: String,
    /// Environment (`meadow`, …).
    pub environment: String,
    /// Image width, height (px).
    pub image_size: [u32; 2],
    /// Samples in time order.
    pub samples: Vec<SampleEntry>,
    /// Parameters the labels were made with (free-form JSON).
    pub parameters: serde_json::Value,
}

impl Manifest {
    /// Read `DIR/manifest.json`.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&path).map_err(|source| DatasetError::File {
            path: path.clone(),
            source,
        })?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| DatasetError::BadManifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        if m.format != MANIFEST_FORMAT {
            return Err(DatasetError::BadManifest {
                path,
                reason: format!("format `{}`, expected `{MANIFEST_FORMAT}`", m.format),
            });
        }
        Ok(m)
    }

    /// Write `DIR/manifest.json`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join("manifest.json");
        let text = serde_json::to_string_pretty(self).map_err(|e| DatasetError::BadManifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        std::fs::write(&path, text).map_err(|source| DatasetError::File { path, source })
    }
}
