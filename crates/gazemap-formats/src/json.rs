//! Shared machinery of the JSON formats: reading a file, checking its `schema` key, and mapping
//! every error — syntax, type, or a semantic check on one element — to a line and column of the
//! original text.
//!
//! Arrays of records are first parsed as raw JSON slices of the original text, so each element
//! is deserialized and validated on its own and any complaint about it points at the line where
//! it starts.

use std::path::Path;

use serde::Deserialize;
use serde_json::value::RawValue;

use crate::{FormatError, Location};

/// A JSON document held in memory with the path it came from.
pub(crate) struct JsonDoc<'a> {
    pub path: &'a Path,
    pub text: &'a str,
}

/// Reads a whole input file. A file that cannot be read is [`FormatError::Io`] naming it (the
/// binary's exit code 2 for a wrong path — absent, a directory, not readable — and 1 for
/// another I/O failure, the same for every input of every command).
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, FormatError> {
    std::fs::read(path).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        action: "cannot read",
        source,
    })
}

/// Opens an input file to be read as a stream, with the errors of [`read_bytes`]
/// ("cannot open").
pub fn open_input(path: &Path) -> Result<std::fs::File, FormatError> {
    std::fs::File::open(path).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        action: "cannot open",
        source,
    })
}

/// Creates an output directory and its parents if needed ("cannot create the output
/// directory").
pub fn create_output_dir(path: &Path) -> Result<(), FormatError> {
    std::fs::create_dir_all(path).map_err(|source| FormatError::Io {
        path: path.to_path_buf(),
        action: "cannot create the output directory",
        source,
    })
}

/// Reads a whole file into a string. A file that is not UTF-8 text (an image given where a JSON
/// file was expected) is bad input located at its first invalid byte, not a read failure.
pub fn read_text(path: &Path) -> Result<String, FormatError> {
    let bytes = read_bytes(path)?;
    String::from_utf8(bytes).map_err(|err| {
        let valid = &err.as_bytes()[..err.utf8_error().valid_up_to()];
        let before = std::str::from_utf8(valid).unwrap_or_default();
        let line = before.matches('\n').count() as u64 + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) as u64 + 1;
        FormatError::Json {
            path: path.to_path_buf(),
            at: Location {
                line,
                column: Some(column),
            },
            message: format!(
                "not UTF-8 text (byte 0x{:02x}): not a JSON file",
                err.as_bytes()[valid.len()]
            ),
        }
    })
}

impl<'a> JsonDoc<'a> {
    /// The location of `slice`, which must be a sub-slice of `self.text`.
    pub fn location_of(&self, slice: &str) -> Location {
        let offset = (slice.as_ptr() as usize).saturating_sub(self.text.as_ptr() as usize);
        let before = &self.text[..offset.min(self.text.len())];
        let line = before.matches('\n').count() as u64 + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) as u64 + 1;
        Location {
            line,
            column: Some(column),
        }
    }

    /// Deserializes `slice` (the whole text or a sub-slice of it), reporting errors at their
    /// place in the whole text with the JSON path of the offending value.
    pub fn parse<T: Deserialize<'a>>(
        &self,
        slice: &'a str,
        prefix: &str,
    ) -> Result<T, FormatError> {
        let start = self.location_of(slice);
        let mut de = serde_json::Deserializer::from_str(slice);
        let value: T = serde_path_to_error::deserialize(&mut de)
            .map_err(|err| self.located(start, prefix, &err.path().to_string(), err.inner()))?;
        de.end()
            .map_err(|err| self.located(start, prefix, "", &err))?;
        Ok(value)
    }

    fn located(
        &self,
        start: Location,
        prefix: &str,
        path: &str,
        inner: &serde_json::Error,
    ) -> FormatError {
        let (line, column) = (inner.line() as u64, inner.column() as u64);
        let at = if line <= 1 {
            Location {
                line: start.line,
                column: Some(start.column.unwrap_or(1) + column.saturating_sub(1)),
            }
        } else {
            Location {
                line: start.line + line - 1,
                column: Some(column),
            }
        };
        let message = if path == "." || path.is_empty() {
            if prefix.is_empty() {
                inner.to_string()
            } else {
                format!("{prefix}: {inner}")
            }
        } else {
            format!("{}: {inner}", join_pointer(prefix, path))
        };
        FormatError::Json {
            path: self.path.to_path_buf(),
            at,
            message: strip_location(&message),
        }
    }

    /// An [`FormatError::InvalidValue`] about the value held in `slice`.
    pub fn invalid(
        &self,
        slice: &str,
        pointer: impl Into<String>,
        reason: impl Into<String>,
    ) -> FormatError {
        FormatError::InvalidValue {
            path: self.path.to_path_buf(),
            at: self.location_of(slice),
            pointer: pointer.into(),
            reason: reason.into(),
        }
    }

    /// Checks the document's `schema` key against `expected` (`gazemap.<kind>/<version>`).
    pub fn check_schema(&self, found: Option<&str>, expected: &str) -> Result<(), FormatError> {
        if found == Some(expected) {
            Ok(())
        } else {
            Err(FormatError::WrongSchema {
                path: self.path.to_path_buf(),
                found: found.unwrap_or_default().to_owned(),
                expected: expected.to_owned(),
            })
        }
    }
}

fn join_pointer(prefix: &str, path: &str) -> String {
    match (prefix.is_empty(), path.starts_with('[')) {
        (true, _) => path.to_owned(),
        (false, true) => format!("{prefix}{path}"),
        (false, false) => format!("{prefix}.{path}"),
    }
}

/// serde_json appends " at line L column C" to its messages; we report the location ourselves.
fn strip_location(message: &str) -> String {
    match message.rfind(" at line ") {
        Some(i) if message[i..].contains(" column ") => message[..i].to_owned(),
        _ => message.to_owned(),
    }
}

/// The raw elements of a JSON array field, each a slice of the original text.
pub(crate) type RawArray<'a> = Vec<&'a RawValue>;

/// Checks a finite number, naming it in the error.
pub(crate) fn finite(
    doc: &JsonDoc<'_>,
    slice: &str,
    pointer: &str,
    value: f64,
) -> Result<f64, FormatError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(doc.invalid(slice, pointer, format!("{value} is not a finite number")))
    }
}
