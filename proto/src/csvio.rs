//! Plain comma-separated tables with a fixed header: the common reader and
//! writer behind the index and ground-truth files. Fields never contain commas
//! or quotes (numbers and short tokens only), so no quoting is needed.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::str::FromStr;

use crate::ProtoError;

/// One data line split into fields, with the header for messages.
pub(crate) struct Fields<'a> {
    header: &'a [&'a str],
    fields: Vec<&'a str>,
}

impl Fields<'_> {
    /// Parses column `i`; the error names the column and the text found.
    pub(crate) fn get<T: FromStr>(&self, i: usize) -> Result<T, String> {
        let raw = self.fields[i].trim();
        raw.parse::<T>()
            .map_err(|_| format!("column `{}`: cannot parse \"{raw}\"", self.header[i]))
    }

    /// A finite float.
    pub(crate) fn finite(&self, i: usize) -> Result<f64, String> {
        let v: f64 = self.get(i)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(format!("column `{}`: {v} is not finite", self.header[i]))
        }
    }

    /// An optional finite float: an empty field is `None`.
    pub(crate) fn opt_finite(&self, i: usize) -> Result<Option<f64>, String> {
        if self.fields[i].trim().is_empty() {
            Ok(None)
        } else {
            self.finite(i).map(Some)
        }
    }

    pub(crate) fn str(&self, i: usize) -> &str {
        self.fields[i].trim()
    }
}

/// Reads every row it can. Returns the rows accepted before the first bad
/// line, and the error for that line if there was one, so that a truncated
/// file still yields everything before the damage.
pub(crate) fn read_rows<T>(
    path: &Path,
    header: &[&str],
    mut parse: impl FnMut(&Fields<'_>) -> Result<T, String>,
) -> (Vec<T>, Option<ProtoError>) {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => return (Vec::new(), Some(ProtoError::io(path, e))),
    };
    let mut rows = Vec::new();
    let mut lines = text.split('\n').enumerate();
    let expected = header.join(",");
    match lines.next() {
        Some((_, first)) if first.trim_end_matches('\r').trim() == expected => {}
        Some((_, first)) => {
            let msg = format!(
                "header: expected \"{expected}\", found \"{}\"",
                first.trim()
            );
            return (rows, Some(ProtoError::line(path, 1, msg)));
        }
        None => return (rows, Some(ProtoError::line(path, 1, "empty file"))),
    }
    let ends_with_newline = text.ends_with('\n');
    let n_lines = text.split('\n').count();
    for (i, line) in lines {
        let line_no = i + 1;
        let line = line.trim_end_matches('\r');
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        let truncated_hint = if !ends_with_newline && i + 1 == n_lines {
            " (the last line has no newline: truncated file?)"
        } else {
            ""
        };
        if fields.len() != header.len() {
            let msg = format!(
                "expected {} columns, found {}{truncated_hint}",
                header.len(),
                fields.len()
            );
            return (rows, Some(ProtoError::line(path, line_no, msg)));
        }
        match parse(&Fields { header, fields }) {
            Ok(row) => rows.push(row),
            Err(msg) => {
                let msg = format!("{msg}{truncated_hint}");
                return (rows, Some(ProtoError::line(path, line_no, msg)));
            }
        }
    }
    (rows, None)
}

/// Reads all rows or fails on the first bad line.
pub(crate) fn read_all<T>(
    path: &Path,
    header: &[&str],
    parse: impl FnMut(&Fields<'_>) -> Result<T, String>,
) -> Result<Vec<T>, ProtoError> {
    match read_rows(path, header, parse) {
        (rows, None) => Ok(rows),
        (_, Some(e)) => Err(e),
    }
}

/// Writes a header and one line per row, through a buffer.
pub(crate) fn write_rows<T>(
    path: &Path,
    header: &[&str],
    rows: impl IntoIterator<Item = T>,
    mut line: impl FnMut(&mut dyn Write, T) -> std::io::Result<()>,
) -> Result<(), ProtoError> {
    let io = |e| ProtoError::io(path, e);
    let file = fs::File::create(path).map_err(io)?;
    let mut w = BufWriter::new(file);
    writeln!(w, "{}", header.join(",")).map_err(io)?;
    for row in rows {
        line(&mut w, row).map_err(io)?;
    }
    w.flush().map_err(io)
}

/// Formats an optional float with `decimals` digits, empty when `None`.
pub(crate) fn opt(v: Option<f64>, decimals: usize) -> String {
    v.map(|x| format!("{x:.decimals$}")).unwrap_or_default()
}
