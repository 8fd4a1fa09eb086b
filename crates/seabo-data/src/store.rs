//! Finding datasets: ids under `MINARI_DATASETS_PATH`, paths, D4RL files; reading `metadata.json`.

use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::error::{DataError, IoContext, Result};
use crate::model::Format;

/// Where a dataset argument points.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// A Minari dataset: its `data/` folder, its id, and its storage format.
    Minari { data_dir: PathBuf, id: String, format: Format },
    /// A D4RL-style HDF5 file with flat arrays.
    D4rl { file: PathBuf },
}

/// The root folder of local Minari datasets: `MINARI_DATASETS_PATH`, else `~/.minari/datasets`.
pub fn datasets_root() -> PathBuf {
    if let Some(p) = std::env::var_os("MINARI_DATASETS_PATH") {
        if !p.is_empty() {
            return PathBuf::from(p);
        }
    }
    let home = std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."));
    home.join(".minari").join("datasets")
}

/// Python's `\w` (on `str`): a Unicode letter, digit or `_`.
fn word(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// Checks an id the way Minari's `parse_dataset_id` does (`DATASET_ID_RE`):
/// `(namespace/)name(-vN)`, the name made of `[-_\w]` (no `.`), the namespace of `[-_\w/]`, at
/// least two characters long and not starting or ending with `/`. Stricter in one point only:
/// an empty namespace part (`a//b`), which would name no folder. Returns whether the id has a
/// version.
pub fn check_id(id: &str) -> Result<bool> {
    let bad = || DataError::BadId(id.to_string());
    let (namespace, name) = match id.rsplit_once('/') {
        Some((ns, name)) => (Some(ns), name),
        None => (None, id),
    };
    if let Some(ns) = namespace {
        // NAMESPACE_RE = [-_\w][-_\w/]*[-_\w]+
        if ns.chars().count() < 2 || ns.starts_with('/') || ns.ends_with('/') || ns.split('/').any(str::is_empty) {
            return Err(bad());
        }
        if !ns.chars().all(|c| word(c) || c == '-' || c == '/') {
            return Err(bad());
        }
    }
    // DATASET_NAME_RE = [-_\w]+? then VERSION_RE = (-v\d+)?
    if name.is_empty() || !name.chars().all(|c| word(c) || c == '-') {
        return Err(bad());
    }
    let has_version =
        version_of(name).is_some_and(|_| name.rsplit_once("-v").is_some_and(|(stem, _)| !stem.is_empty()));
    Ok(has_version)
}

/// The Minari releases whose datasets the current Minari line (0.5) loads: its
/// `supported_dataset_versions`.
pub const MINARI_ACCEPTED: &[&str] = &["0.4.0", "0.4.1", "0.4.2", "0.4.3", "0.5.0", "0.5.1", "0.5.2", "0.5.3", "0.5.4"];

/// Written when nothing better is known: the newest release in [`MINARI_ACCEPTED`].
pub const DEFAULT_MINARI_VERSION: &str = "0.5.4";

static INSTALLED_MINARI: std::sync::RwLock<Option<String>> = std::sync::RwLock::new(None);

/// Tells the writers which Minari is installed (the Python extension does, from
/// `importlib.metadata.version("minari")`), so that datasets name a version it accepts.
pub fn set_installed_minari_version(version: Option<String>) {
    *INSTALLED_MINARI.write().unwrap_or_else(|e| e.into_inner()) = version;
}

/// The `minari_version` a new dataset records. Minari refuses to load a dataset whose
/// `minari_version` is not in its `supported_dataset_versions`, which always holds its own
/// version. So: the installed Minari's version when known ([`set_installed_minari_version`],
/// else `SEABO_MINARI_VERSION`); else the source's own when it is one the current Minari line
/// accepts ([`MINARI_ACCEPTED`]); else [`DEFAULT_MINARI_VERSION`].
pub fn minari_version_to_write(source: Option<&str>) -> String {
    if let Some(v) = INSTALLED_MINARI.read().unwrap_or_else(|e| e.into_inner()).clone() {
        return v;
    }
    if let Ok(v) = std::env::var("SEABO_MINARI_VERSION") {
        if !v.trim().is_empty() {
            return v.trim().to_string();
        }
    }
    match source {
        Some(v) if MINARI_ACCEPTED.contains(&v) => v.to_string(),
        _ => DEFAULT_MINARI_VERSION.to_string(),
    }
}

/// The `N` of a name ending in `-vN`.
fn version_of(name: &str) -> Option<u64> {
    let (_, v) = name.rsplit_once("-v")?;
    if v.is_empty() || !v.chars().all(|c| c.is_ascii_digit()) {
        return None;
    }
    v.parse().ok()
}

/// Resolves a dataset argument: a path (a dataset folder, its `data/` folder, a
/// `main_data.hdf5`, or a D4RL `.hdf5`/`.h5` file) or an id under [`datasets_root`].
/// An id without `-vN` picks the highest local version, as Minari does.
pub fn resolve(arg: &str) -> Result<Source> {
    let p = Path::new(arg);
    if p.exists() {
        return resolve_path(p);
    }
    let root = datasets_root();
    let has_version = check_id(arg).map_err(|_| DataError::NoSuchPath(p.to_path_buf()))?;
    let id = if has_version { arg.to_string() } else { latest_version(&root, arg)? };
    let dir = root.join(&id);
    if !dir.exists() {
        return Err(DataError::NotFound { id: arg.to_string(), looked_in: dir.display().to_string() });
    }
    resolve_path(&dir).map(|s| match s {
        Source::Minari { data_dir, format, .. } => Source::Minari { data_dir, id, format },
        other => other,
    })
}

fn latest_version(root: &Path, name: &str) -> Result<String> {
    let path = root.join(name);
    let (parent, stem) = match path.parent() {
        Some(p) => (p.to_path_buf(), path.file_name().unwrap_or_default().to_string_lossy().to_string()),
        None => (root.to_path_buf(), name.to_string()),
    };
    let mut best: Option<(u64, String)> = None;
    if let Ok(entries) = std::fs::read_dir(&parent) {
        for e in entries.flatten() {
            let n = e.file_name().to_string_lossy().to_string();
            if let Some(rest) = n.strip_prefix(&stem) {
                if let Some(v) = rest.strip_prefix("-v").and_then(|v| v.parse::<u64>().ok()) {
                    if best.as_ref().is_none_or(|(b, _)| v > *b) {
                        best = Some((v, n));
                    }
                }
            }
        }
    }
    match best {
        Some((_, n)) => {
            let id = match name.rsplit_once('/') {
                Some((ns, _)) => format!("{ns}/{n}"),
                None => n,
            };
            Ok(id)
        }
        None => Err(DataError::NotFound { id: name.to_string(), looked_in: format!("{}-v*", path.display()) }),
    }
}

fn resolve_path(p: &Path) -> Result<Source> {
    if p.is_file() {
        let parent = p.parent().unwrap_or(Path::new("."));
        if p.file_name().is_some_and(|n| n == "main_data.hdf5") && parent.join("metadata.json").exists() {
            return minari_source(parent);
        }
        return Ok(Source::D4rl { file: p.to_path_buf() });
    }
    if p.join("metadata.json").is_file() {
        return minari_source(p);
    }
    if p.join("data").join("metadata.json").is_file() {
        return minari_source(&p.join("data"));
    }
    Err(DataError::Corrupt {
        path: p.to_path_buf(),
        format: "Minari",
        detail: "no data/metadata.json in this folder".into(),
    })
}

fn minari_source(data_dir: &Path) -> Result<Source> {
    let meta = read_metadata(data_dir)?;
    let format: Format = meta.get("data_format").and_then(Value::as_str).unwrap_or("hdf5").parse()?;
    let id = meta
        .get("dataset_id")
        .and_then(Value::as_str)
        .map(str::to_string)
        .unwrap_or_else(|| data_dir.display().to_string());
    Ok(Source::Minari { data_dir: data_dir.to_path_buf(), id, format })
}

/// Reads `data/metadata.json`, keeping its key order.
pub fn read_metadata(data_dir: &Path) -> Result<Map<String, Value>> {
    let path = data_dir.join("metadata.json");
    let text = std::fs::read_to_string(&path).io("cannot read", &path)?;
    let v: Value = parse_python_json(&text).map_err(|source| DataError::Json { path: path.clone(), source })?;
    match v {
        Value::Object(m) => Ok(m),
        _ => Err(DataError::Corrupt { path, format: "Minari", detail: "metadata.json is not a JSON object".into() }),
    }
}

/// Parses JSON as Python's `json` module writes it: the bare `NaN`, `Infinity` and `-Infinity`
/// it writes for non-finite floats (e.g. a space's unbounded `low`) are read as `null`; the same
/// words inside strings are left alone.
pub(crate) fn parse_python_json(text: &str) -> serde_json::Result<Value> {
    let mut strict = String::with_capacity(text.len());
    let (mut in_string, mut escaped) = (false, false);
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            (in_string, escaped) = (escaped || c != '"', !escaped && c == '\\');
        } else if c == '"' {
            in_string = true;
        } else if let Some(word) = ["-Infinity", "Infinity", "NaN"].into_iter().find(|w| rest.starts_with(w)) {
            strict.push_str("null");
            rest = &rest[word.len()..];
            continue;
        }
        strict.push(c);
        rest = &rest[c.len_utf8()..];
    }
    serde_json::from_str(&strict)
}

/// Writes `metadata.json` the way Python's `json.dump` does (`", "` and `": "` separators), so
/// Minari reads it back unchanged. (A `Value` holds no non-finite floats: they were read as
/// `null`.)
pub fn write_json_file(path: &Path, value: &Value) -> Result<()> {
    let mut s = String::new();
    python_json(value, &mut s);
    std::fs::write(path, s).io("cannot write", path)
}

/// Serializes like Python's `json.dumps` with default settings.
pub fn python_json(v: &Value, out: &mut String) {
    match v {
        Value::Object(m) => {
            out.push('{');
            for (i, (k, v)) in m.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                out.push_str(&serde_json::to_string(k).expect("a string serializes"));
                out.push_str(": ");
                python_json(v, out);
            }
            out.push('}');
        }
        Value::Array(a) => {
            out.push('[');
            for (i, v) in a.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                python_json(v, out);
            }
            out.push(']');
        }
        Value::Number(n) if n.is_f64() => {
            let f = n.as_f64().expect("f64");
            if f.fract() == 0.0 && f.abs() < 1e16 {
                out.push_str(&format!("{f:.1}"));
            } else {
                out.push_str(&n.to_string());
            }
        }
        other => out.push_str(&other.to_string()),
    }
}

/// Size of a folder in MB, rounded to 0.1, as Minari's `get_size` reports it.
pub fn folder_size_mb(dir: &Path) -> f64 {
    fn walk(p: &Path) -> u64 {
        let mut total = 0;
        if let Ok(rd) = std::fs::read_dir(p) {
            for e in rd.flatten() {
                let path = e.path();
                if let Ok(md) = e.metadata() {
                    total += if md.is_dir() { walk(&path) } else { md.len() };
                }
            }
        }
        total
    }
    (walk(dir) as f64 / 1e6 * 10.0).round() / 10.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_checked_like_minari() {
        assert!(check_id("mujoco/hopper/medium-v0").unwrap());
        assert!(check_id("D4RL/pointmaze/umaze-dense-v2").unwrap());
        assert!(!check_id("hopper-medium").unwrap());
        assert!(check_id("a b-v0").is_err());
        assert!(check_id("../x-v0").is_err());
        assert!(check_id("").is_err());
        // what Minari's DATASET_ID_RE refuses: a '.', a one-letter namespace, a leading '/'
        for bad in ["t/x.y-v0", "ns/x-v0.1", "a/x-v0", "/ns/x-v0", "ns//x-v0", "ns/", "ns/.x-v0"] {
            assert!(check_id(bad).is_err(), "{bad}");
        }
        assert!(check_id("ab/x-v0").unwrap());
        assert!(check_id("name_2-v10").unwrap());
    }

    #[test]
    fn python_json_matches_json_dumps() {
        let v: Value = serde_json::from_str(r#"{"a": [1, 2.5, 3.0], "b": {"c": "d"}, "e": null, "f": true}"#).unwrap();
        let mut s = String::new();
        python_json(&v, &mut s);
        assert_eq!(s, r#"{"a": [1, 2.5, 3.0], "b": {"c": "d"}, "e": null, "f": true}"#);
    }

    #[test]
    fn python_json_reads_bare_non_finite_floats_outside_strings() {
        let v =
            parse_python_json(r#"{"low": [-Infinity, 0.5], "x": NaN, "s": "NaN \" Infinity", "h": Infinity}"#).unwrap();
        assert_eq!(v["low"], serde_json::json!([null, 0.5]));
        assert!(v["x"].is_null() && v["h"].is_null());
        assert_eq!(v["s"], "NaN \" Infinity", "words inside strings are kept");
    }
}
