//! The `[recorder]` section of the launch file.

use perch_channels::{Geometry, GeometryError};
use perch_common::{ConfigError, PipelineFile, RtConfig};
use perch_mcap::SinkConfig;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The `[recorder]` section of `pipeline.toml`. Every key has a default, so an absent section
/// records into `recordings/` beside the launch file, one file per landing, no size limit.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {
    /// Where the MCAP files go (created if missing); relative to the launch file's directory.
    pub output_dir: PathBuf,
    /// Start a new file when the current one reaches this size, MiB (0: no size limit).
    /// Fractions are allowed (e.g. 0.5).
    pub rotate_mb: f64,
    /// Start a new file each time the setpoint phase enters `landing` (from any phase other
    /// than `hold`: a resumed landing stays in its file).
    pub rotate_per_landing: bool,
    /// Chunk compression: "zstd" (default) or "none".
    pub compression: String,
    /// The periodic drain and housekeeping interval, ms (default 100): samples are drained on
    /// every event and at least this often; files are flushed and stats published each second.
    pub interval_ms: u64,
    /// Real-time settings (see [`RtConfig`]).
    pub rt: RtConfig,
    /// Write the Foxglove well-known channels (`/tf`, `/scene`, `/path/reference`,
    /// `/path/follower`, `/log`) beside the perch channels, so Foxglove's 3D panel shows the
    /// recording (default true).
    pub well_known: bool,
    /// The scene's geometry (the cone from `[safety]`, the vehicles from `[guidance]` and
    /// `[view]`): not a key of `[recorder]`, read by [`load`](Self::load).
    #[serde(skip)]
    pub geometry: Geometry,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            output_dir: PathBuf::from("recordings"),
            rotate_mb: 0.0,
            rotate_per_landing: true,
            compression: "zstd".into(),
            interval_ms: 100,
            rt: RtConfig::default(),
            well_known: true,
            geometry: Geometry::default(),
        }
    }
}

/// The largest `rotate_mb`, MiB (1 TiB): a file is rotated long before.
pub const MAX_ROTATE_MB: f64 = 1_048_576.0;

/// A value of `[recorder]` is out of range.
#[derive(Debug, thiserror::Error)]
#[error("{path}: in [recorder]: `{key}` {why}")]
pub struct InvalidValue {
    /// The launch file.
    pub path: PathBuf,
    /// The key.
    pub key: &'static str,
    /// What was expected.
    pub why: String,
}

/// Loading `[recorder]` failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file or the section's keys and types.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A value is out of range.
    #[error(transparent)]
    Invalid(#[from] InvalidValue),
    /// A key of the scene's geometry (in `[safety]`, `[guidance]` or `[view]`) is unusable.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
}

impl RecorderConfig {
    /// Reads `[recorder]` (defaults when absent), checks it and resolves `output_dir` against the
    /// launch file's directory.
    pub fn load(file: &PipelineFile) -> Result<Self, LoadError> {
        let mut cfg: Self = match file.section_or_default("recorder") {
            Err(ConfigError::Section {
                path,
                section,
                cause,
            }) => {
                // toml's type errors do not say which key: find it by trying each key alone
                // (every key has a default)
                let key = file
                    .table
                    .get("recorder")
                    .and_then(|t| t.as_table())
                    .and_then(|t| {
                        t.iter().find(|(k, v)| {
                            let mut one = toml::Table::new();
                            one.insert((*k).clone(), (*v).clone());
                            toml::Value::Table(one).try_into::<Self>().is_err()
                        })
                    })
                    .map(|(k, _)| k.clone());
                let cause = match key {
                    Some(k) if !cause.contains(&format!("`{k}`")) => format!("`{k}`: {cause}"),
                    _ => cause,
                };
                return Err(ConfigError::Section {
                    path,
                    section,
                    cause,
                }
                .into());
            }
            other => other?,
        };
        let bad = |key, why: &str| InvalidValue {
            path: file.path.clone(),
            key,
            why: why.to_string(),
        };
        if !(cfg.rotate_mb.is_finite() && (0.0..=MAX_ROTATE_MB).contains(&cfg.rotate_mb)) {
            return Err(bad(
                "rotate_mb",
                &format!(
                    "is {}, must be a size in MiB >= 0 (0: no limit) and at most {MAX_ROTATE_MB} \
                     (1 TiB)",
                    cfg.rotate_mb
                ),
            )
            .into());
        }
        if cfg.compression != "zstd" && cfg.compression != "none" {
            return Err(bad("compression", "must be \"zstd\" or \"none\"").into());
        }
        if cfg.interval_ms == 0 || cfg.interval_ms > 1000 {
            return Err(bad(
                "interval_ms",
                &format!("is {}, must be 1 to 1000 (ms)", cfg.interval_ms),
            )
            .into());
        }
        if cfg.output_dir.as_os_str().is_empty() {
            return Err(bad("output_dir", "must name a directory").into());
        }
        cfg.output_dir = resolve(&file.path, &cfg.output_dir);
        cfg.geometry = Geometry::load(file)?;
        Ok(cfg)
    }
    /// The size limit in bytes (0: none; a hand-built value out of range saturates).
    pub fn rotate_bytes(&self) -> u64 {
        (self.rotate_mb.clamp(0.0, MAX_ROTATE_MB) * 1024.0 * 1024.0) as u64
    }
    /// What the [`Sink`](perch_mcap::Sink) is told: the directory, the rotation, the
    /// compression (`"zstd"`, else none), the well-known channels and their geometry.
    pub fn sink_config(&self) -> SinkConfig {
        SinkConfig {
            output_dir: self.output_dir.clone(),
            rotate_bytes: self.rotate_bytes(),
            rotate_per_landing: self.rotate_per_landing,
            zstd: self.compression == "zstd",
            well_known: self.well_known,
            geometry: self.geometry.clone(),
        }
    }
}

fn resolve(config_path: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        return p.to_path_buf();
    }
    match config_path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(p),
        _ => p.to_path_buf(),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<RecorderConfig, LoadError> {
        let f = PipelineFile::parse(PathBuf::from("/etc/perch/pipeline.toml"), text)?;
        RecorderConfig::load(&f)
    }

    #[test]
    fn absent_section_gives_defaults_relative_to_the_file() {
        let c = load("[pipeline]\nnamespace = \"x\"\n").expect("defaults");
        assert_eq!(c.output_dir, PathBuf::from("/etc/perch/recordings"));
        assert!(c.rotate_per_landing);
        assert_eq!(c.rotate_bytes(), 0);
    }

    #[test]
    fn keys_are_read_and_absolute_dirs_kept() {
        let c = load("[recorder]\noutput_dir = \"/tmp/r\"\nrotate_mb = 0.5\nrotate_per_landing = false\ncompression = \"none\"\n")
            .expect("valid");
        assert_eq!(c.output_dir, PathBuf::from("/tmp/r"));
        assert_eq!(c.rotate_bytes(), 512 * 1024);
        assert!(!c.rotate_per_landing);
    }

    #[test]
    fn unknown_key_wrong_type_and_range_are_errors_naming_the_key() {
        let e = load("[recorder]\nrotate_gb = 1\n").unwrap_err().to_string();
        assert!(
            e.contains("rotate_gb") && e.contains("pipeline.toml"),
            "{e}"
        );
        let e = load("[recorder]\nrotate_mb = \"big\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rotate_mb"), "{e}");
        let e = load("[recorder]\nrotate_mb = -1.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("rotate_mb") && e.contains(">= 0"), "{e}");
        let e = load("[recorder]\ncompression = \"lz4\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("compression"), "{e}");
    }

    #[test]
    fn every_numeric_key_refuses_nan_infinite_negative_and_absurd_values_naming_the_key() {
        let cases = [
            ("rotate_mb", "nan"),
            ("rotate_mb", "inf"),
            ("rotate_mb", "-inf"),
            ("rotate_mb", "-1.0"),
            ("rotate_mb", "1e300"),
            ("rotate_mb", "1048577.0"),
            ("interval_ms", "0"),
            ("interval_ms", "-1"),
            ("interval_ms", "1001"),
            // made nanoseconds, it would wrap
            ("interval_ms", "18446744073710"),
            ("interval_ms", "1.5"),
            ("rt", "{ cpu = 5000 }"),
            ("rt", "{ fifo_priority = -1 }"),
            ("rt", "{ timer_slack_ns = 18446744073710 }"),
        ];
        for (key, value) in cases {
            let e = load(&format!("[recorder]\n{key} = {value}\n"))
                .expect_err(&format!("{key} = {value}"))
                .to_string();
            assert!(
                e.contains(key) && e.contains("pipeline.toml"),
                "{key} = {value}: {e}"
            );
        }
        // the bounds themselves load
        let c = load("[recorder]\nrotate_mb = 1048576.0\ninterval_ms = 1000\n").expect("bounds");
        assert_eq!(c.rotate_bytes(), 1 << 40);
    }
}
