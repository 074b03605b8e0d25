//! Errors that name the file, the line and the field.

use std::fmt;
use std::path::{Path, PathBuf};

/// A refused input file (or flag value): where, which field, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileError {
    /// The file (or `<command line>` for a flag).
    pub path: PathBuf,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// The offending field, when known.
    pub field: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl FileError {
    /// An error at byte `offset` of `src`.
    pub fn at(
        path: &Path,
        src: &str,
        offset: Option<usize>,
        field: Option<&str>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            path: path.to_path_buf(),
            line: offset.map(|o| line_of(src, o)),
            field: field.map(str::to_owned),
            message: message.into(),
        }
    }

    /// A `toml` parse or type error, with its span turned into a line and the field name
    /// recovered from the message or the text at the span.
    pub fn from_toml(path: &Path, src: &str, err: &toml::de::Error) -> Self {
        let offset = err.span().map(|s| s.start);
        let msg = err.message().trim().to_owned();
        let field = field_from_message(&msg).or_else(|| offset.and_then(|o| key_at_line(src, o)));
        Self::at(path, src, offset, field.as_deref(), msg)
    }
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if let Some(field) = &self.field {
            write!(f, ": field `{field}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for FileError {}

/// A `--flag` value that names neither a preset nor a `.toml` file: `expected` lists the presets.
/// Otherwise the file's text.
pub fn read_toml_spec(
    flag: &str,
    spec: &str,
    expected: &str,
) -> Result<(PathBuf, String), FileError> {
    let path = Path::new(spec);
    if path.extension().and_then(|e| e.to_str()) != Some("toml") {
        return Err(FileError {
            path: "<command line>".into(),
            line: None,
            field: Some(flag.into()),
            message: format!("unknown value `{spec}` (expected {expected} or a .toml file)"),
        });
    }
    let src = std::fs::read_to_string(path).map_err(|e| FileError {
        path: path.to_path_buf(),
        line: None,
        field: None,
        message: format!("cannot read: {e}"),
    })?;
    Ok((path.to_path_buf(), src))
}

/// The error of a CSV file at `line` (when known) in column `field`.
pub fn csv_error(path: &Path, line: Option<usize>, field: &str, message: String) -> FileError {
    FileError {
        path: path.into(),
        line,
        field: Some(field.into()),
        message,
    }
}

/// A CSV file's header and its records, each with its 1-based line, fields trimmed; a file
/// the CSV reader refuses is refused naming the line.
pub fn csv_rows(
    path: &Path,
    src: &str,
) -> Result<(csv::StringRecord, Vec<(usize, csv::StringRecord)>), FileError> {
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(src.as_bytes());
    let header = rd
        .headers()
        .map_err(|e| csv_error(path, Some(1), "header", e.to_string()))?
        .clone();
    let mut rows = Vec::new();
    for rec in rd.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line() as usize);
            csv_error(path, line, "row", e.to_string())
        })?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        rows.push((line, rec));
    }
    Ok((header, rows))
}

/// 1-based line number of byte `offset` in `src`.
pub fn line_of(src: &str, offset: usize) -> usize {
    let end = offset.min(src.len());
    src.as_bytes()[..end]
        .iter()
        .filter(|b| **b == b'\n')
        .count()
        + 1
}

/// The key of a `key = value` line that contains byte `offset`.
fn key_at_line(src: &str, offset: usize) -> Option<String> {
    let end = offset.min(src.len());
    let start = src[..end].rfind('\n').map_or(0, |i| i + 1);
    let line = src[start..].lines().next()?;
    let (key, _) = line.split_once('=')?;
    let key = key.trim().trim_matches('"');
    (!key.is_empty()).then(|| key.to_owned())
}

/// `unknown field `x`` and `missing field `x`` name their field in backticks.
fn field_from_message(msg: &str) -> Option<String> {
    for pre in [
        "unknown field `",
        "missing field `",
        "duplicate field `",
        "duplicate key `",
    ] {
        if let Some(i) = msg.find(pre) {
            let rest = &msg[i + pre.len()..];
            return rest.split('`').next().map(str::to_owned);
        }
    }
    None
}
