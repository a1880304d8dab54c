//! `spf.toml`: one section per command, plus `[io.topics]`.

use std::path::Path;

use anyhow::Context;
use serde::de::DeserializeOwned;
use spf_io::topics::TopicConfig;

/// Section `[section]` of the TOML file at `path` (its `Default` when absent) and `[io.topics]`.
pub fn section_from_toml<T: DeserializeOwned + Default>(
    path: &Path,
    section: &str,
) -> anyhow::Result<(T, TopicConfig)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let root: toml::Table =
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let value = match root.get(section) {
        Some(v) => v
            .clone()
            .try_into()
            .with_context(|| format!("{}: [{section}]", path.display()))?,
        None => T::default(),
    };
    Ok((value, TopicConfig::from_toml(&text)?))
}
