//! The launch file (`pipeline.toml`): one file describes the whole pipeline, one section per
//! process. Every process reads its own section; unknown keys are errors that name the file, the
//! section and the key.

use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// Reading the launch file failed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read the config file {path}: {cause}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{path} is not valid TOML: {cause}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// toml's reason, with line and column.
        cause: String,
    },
    /// A section is missing.
    #[error("{path}: the section [{section}] is missing")]
    MissingSection {
        /// The file.
        path: PathBuf,
        /// The section.
        section: String,
    },
    /// A section does not match what the process expects.
    #[error("{path}: in [{section}]: {cause}")]
    Section {
        /// The file.
        path: PathBuf,
        /// The section.
        section: String,
        /// serde's reason (names the key and what was expected).
        cause: String,
    },
}

/// A parsed launch file.
#[derive(Debug, Clone)]
pub struct PipelineFile {
    /// Where it was read from.
    pub path: PathBuf,
    /// Its contents.
    pub table: toml::Table,
}

impl PipelineFile {
    /// Reads and parses `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref().to_path_buf();
        let text = std::fs::read_to_string(&path).map_err(|cause| ConfigError::Read {
            path: path.clone(),
            cause,
        })?;
        Self::parse(path, &text)
    }
    /// Parses `text` as if read from `path`.
    pub fn parse(path: PathBuf, text: &str) -> Result<Self, ConfigError> {
        let table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    path: path.clone(),
                    cause: e.to_string(),
                })?;
        Ok(Self { path, table })
    }
    /// Deserialises the section `name` (a dotted path such as `mocap` or `sim.natnet`).
    pub fn section<T: DeserializeOwned>(&self, name: &str) -> Result<T, ConfigError> {
        let mut v: Option<&toml::Value> = None;
        let mut table = &self.table;
        for part in name.split('.') {
            match table.get(part) {
                Some(toml::Value::Table(t)) => {
                    v = table.get(part);
                    table = t;
                }
                _ => {
                    return Err(ConfigError::MissingSection {
                        path: self.path.clone(),
                        section: name.into(),
                    })
                }
            }
        }
        let v = v.cloned().ok_or_else(|| ConfigError::MissingSection {
            path: self.path.clone(),
            section: name.into(),
        })?;
        // serde_path_to_error names the key of a wrong type ("bang_bang.dec: invalid type ...")
        serde_path_to_error::deserialize(v).map_err(
            |e: serde_path_to_error::Error<toml::de::Error>| {
                let key = e.path().to_string();
                let msg = e.inner().message().trim().to_string();
                ConfigError::Section {
                    path: self.path.clone(),
                    section: name.into(),
                    cause: if key.is_empty() || key == "." || msg.contains(&format!("`{key}`")) {
                        msg
                    } else {
                        format!("key `{key}`: {msg}")
                    },
                }
            },
        )
    }
    /// Like [`section`](Self::section), but an absent section gives the default.
    pub fn section_or_default<T: DeserializeOwned + Default>(
        &self,
        name: &str,
    ) -> Result<T, ConfigError> {
        match self.section(name) {
            Err(ConfigError::MissingSection { .. }) => Ok(T::default()),
            other => other,
        }
    }
    /// The pipeline's namespace: `PERCH_NS` from the environment, else `[pipeline] namespace`,
    /// else `default`.
    pub fn namespace(&self) -> Result<String, String> {
        if std::env::var(perch_ipc::NAMESPACE_ENV).is_ok() {
            return perch_ipc::namespace_from_env();
        }
        let ns = self
            .table
            .get("pipeline")
            .and_then(|p| p.get("namespace"))
            .and_then(|n| n.as_str())
            .unwrap_or(perch_ipc::DEFAULT_NAMESPACE)
            .to_string();
        perch_ipc::validate_namespace(&ns)?;
        Ok(ns)
    }
}
