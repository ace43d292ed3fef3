//! Study definitions: a TOML file with one section per stage.
//!
//! The file is parsed in one go into the project's typed study schema (every
//! section `deny_unknown_fields`), so an unknown key or a wrong type is reported
//! with file, line and column by the TOML parser. The typed value is then kept
//! as JSON (with defaults filled in): each stage hashes its own section.

use anyhow::{Result, anyhow};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// A loaded, validated study.
#[derive(Debug, Clone)]
pub struct Study {
    /// The study file as given.
    pub file: PathBuf,
    /// Directory of the study file; relative paths inside it resolve against it.
    pub root: PathBuf,
    pub name: String,
    /// The artifact store (`[study] artifacts`, overridable by `MIDSOLE_ARTIFACTS`).
    pub store_dir: PathBuf,
    /// All sections, defaults filled in.
    pub sections: serde_json::Value,
}

/// The 1-based line where `key` is set in `[section]` of a TOML text (the
/// section's own `key = ...` line), if it is set there.
pub fn key_line(text: &str, section: &str, key: &str) -> Option<usize> {
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if let Some(h) = t.strip_prefix('[').and_then(|h| h.split(']').next()) {
            current = h.trim().to_string();
            continue;
        }
        if current == section
            && let Some((k, _)) = t.split_once('=')
            && k.trim().trim_matches('"') == key
        {
            return Some(i + 1);
        }
    }
    None
}

/// Error for a study file that does not parse or validate; the message names the
/// file and, where the parser knows it, the line and column.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct StudyError {
    pub file: String,
    pub message: String,
}

impl Study {
    /// Parse `path` into the schema `C` (which must have a `study` section with
    /// `name` and `artifacts`).
    pub fn load<C: DeserializeOwned + Serialize>(path: &Path) -> Result<(Study, C)> {
        let text = std::fs::read_to_string(path).map_err(|e| StudyError {
            file: path.display().to_string(),
            message: format!("cannot read study file: {e}"),
        })?;
        let typed: C = toml::from_str(&text)
            .map_err(|e| StudyError { file: path.display().to_string(), message: e.to_string().trim().to_string() })?;
        let sections = serde_json::to_value(&typed)?;
        let root = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let root = if root.as_os_str().is_empty() { PathBuf::from(".") } else { root };
        let s = sections.get("study").ok_or_else(|| anyhow!("{}: missing [study] section", path.display()))?;
        let name = s.get("name").and_then(|v| v.as_str()).unwrap_or("study").to_string();
        let artifacts = s.get("artifacts").and_then(|v| v.as_str()).unwrap_or("../artifacts");
        let store_dir = match std::env::var_os("MIDSOLE_ARTIFACTS") {
            Some(p) => PathBuf::from(p),
            None => root.join(artifacts),
        };
        Ok((Study { file: path.to_path_buf(), root, name, store_dir, sections }, typed))
    }

    /// The config section of a stage (JSON null when the file has none).
    pub fn section(&self, name: &str) -> &serde_json::Value {
        self.sections.get(name).unwrap_or(&serde_json::Value::Null)
    }

    /// Resolve a path written in the study file (relative to the file's folder).
    pub fn resolve(&self, p: &str) -> PathBuf {
        let path = Path::new(p);
        if path.is_absolute() { path.to_path_buf() } else { self.root.join(path) }
    }

    /// Error naming this study file, the line of `[section] key` in `text` (when
    /// the file has it) and the key.
    pub fn key_error_at(&self, text: &str, section: &str, key: &str, message: impl std::fmt::Display) -> anyhow::Error {
        let at = key_line(text, section, key).map(|l| format!("line {l}: ")).unwrap_or_default();
        anyhow::Error::new(StudyError {
            file: self.file.display().to_string(),
            message: format!("{at}key `{section}.{key}`: {message}"),
        })
    }

    /// Error naming this study file and a key.
    pub fn key_error(&self, key: &str, message: impl std::fmt::Display) -> anyhow::Error {
        anyhow::Error::new(StudyError {
            file: self.file.display().to_string(),
            message: format!("key `{key}`: {message}"),
        })
    }
}
