//! Shared line parsing for the whitespace/tab-separated numeric dataset files (MRCLAM, Victoria
//! Park): `#` starts a comment (whole line or trailing), blank lines are skipped, every data line
//! has a fixed number of numeric columns. Every failure is a [`DatasetError`] that names the file,
//! the 1-based line number and, where it applies, the 1-based column and its name. No input panics.

use std::path::{Path, PathBuf};

/// How far a time stamp may step backwards before the file is rejected \[s\].
///
/// Both datasets write times with millisecond resolution (MRCLAM: Unix epoch seconds with three
/// decimals; Victoria Park: seconds with three decimals), and samples of one stream can be stamped
/// by different clocks/threads before being rounded, so a step back of one least-significant digit
/// (1 ms) is a rounding artefact, not a reordering. A larger step back means the rows are out of
/// order and merging on a common clock would silently be wrong, so it is an error. Steps back within
/// the tolerance are clamped to the previous time, so every time column handed on is non-decreasing.
/// (The shipped files contain no backward step at all.)
pub const TIME_BACKWARDS_TOLERANCE: f64 = 1e-3;

/// A dataset file that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file (or directory) could not be opened or read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A line is not valid UTF-8 text.
    #[error("{}:{line}: not UTF-8 text", path.display())]
    NotText { path: PathBuf, line: usize },
    /// A data line has the wrong number of whitespace-separated fields.
    #[error("{}:{line}: expected {expected} columns ({columns}), found {found}", path.display())]
    ColumnCount { path: PathBuf, line: usize, expected: usize, found: usize, columns: String },
    /// A field is not a number.
    #[error("{}:{line}: column {column} ({name}): `{text}` is not a number", path.display())]
    NotANumber { path: PathBuf, line: usize, column: usize, name: &'static str, text: String },
    /// A field parses to NaN or ±infinity.
    #[error("{}:{line}: column {column} ({name}): value {value} is not finite", path.display())]
    NonFinite { path: PathBuf, line: usize, column: usize, name: &'static str, value: f64 },
    /// The time column steps backwards by more than [`TIME_BACKWARDS_TOLERANCE`].
    #[error(
        "{}:{line}: column {column} ({name}): time {time} is {} s before the previous row's {previous} \
         (tolerance {TIME_BACKWARDS_TOLERANCE} s)",
        path.display(), previous - time
    )]
    TimeBackwards { path: PathBuf, line: usize, column: usize, name: &'static str, time: f64, previous: f64 },
    /// A field is numeric but not acceptable (e.g. an id that is not a positive integer).
    #[error("{}:{line}: column {column} ({name}): value {value}: {reason}", path.display())]
    InvalidValue { path: PathBuf, line: usize, column: usize, name: &'static str, value: f64, reason: &'static str },
    /// The same key appears twice (e.g. a barcode listed for two subjects).
    #[error("{}:{line}: column {column} ({name}): {key} already given on line {first_line}", path.display())]
    Duplicate { path: PathBuf, line: usize, column: usize, name: &'static str, key: u32, first_line: usize },
    /// The file has no data lines, but at least one is needed.
    #[error("{}: no data lines", path.display())]
    Empty { path: PathBuf },
}

/// One parsed data line: its 1-based line number in the file and its values, column by column.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row<const N: usize> {
    pub line: usize,
    pub values: [f64; N],
}

/// The layout of a numeric table: its column names (used in errors) and which column, if any, is a
/// time that must be non-decreasing (within [`TIME_BACKWARDS_TOLERANCE`]).
#[derive(Clone, Copy, Debug)]
pub struct Schema<const N: usize> {
    pub columns: [&'static str; N],
    pub time_column: Option<usize>,
}

/// Reads and parses the table in `path`. An unreadable file is [`DatasetError::Io`].
pub fn read_table<const N: usize>(path: &Path, schema: &Schema<N>) -> Result<Vec<Row<N>>, DatasetError> {
    let bytes = std::fs::read(path).map_err(|source| DatasetError::Io { path: path.to_path_buf(), source })?;
    parse_table(path, &bytes, schema)
}

/// Parses the table in `bytes`; `path` only labels errors. Never panics.
pub fn parse_table<const N: usize>(path: &Path, bytes: &[u8], schema: &Schema<N>) -> Result<Vec<Row<N>>, DatasetError> {
    let mut rows = Vec::new();
    let mut previous_time: Option<f64> = None;
    for (index, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line = index + 1;
        let text = std::str::from_utf8(raw).map_err(|_| DatasetError::NotText { path: path.to_path_buf(), line })?;
        let data = match text.find('#') {
            Some(at) => &text[..at],
            None => text,
        };
        let fields: Vec<&str> = data.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        if fields.len() != N {
            return Err(DatasetError::ColumnCount {
                path: path.to_path_buf(),
                line,
                expected: N,
                found: fields.len(),
                columns: schema.columns.join(", "),
            });
        }
        let mut values = [0.0; N];
        for (column, (field, value)) in fields.iter().zip(values.iter_mut()).enumerate() {
            let name = schema.columns[column];
            let parsed: f64 = field.parse().map_err(|_| DatasetError::NotANumber {
                path: path.to_path_buf(),
                line,
                column: column + 1,
                name,
                text: (*field).chars().take(40).collect(),
            })?;
            if !parsed.is_finite() {
                return Err(DatasetError::NonFinite {
                    path: path.to_path_buf(),
                    line,
                    column: column + 1,
                    name,
                    value: parsed,
                });
            }
            *value = parsed;
        }
        if let Some(tc) = schema.time_column.filter(|&c| c < N) {
            let t = values[tc];
            if let Some(prev) = previous_time {
                if t < prev - TIME_BACKWARDS_TOLERANCE {
                    return Err(DatasetError::TimeBackwards {
                        path: path.to_path_buf(),
                        line,
                        column: tc + 1,
                        name: schema.columns[tc],
                        time: t,
                        previous: prev,
                    });
                }
                values[tc] = t.max(prev);
            }
            previous_time = Some(values[tc]);
        }
        rows.push(Row { line, values });
    }
    Ok(rows)
}

/// Interprets `value` (column `column`, 0-based, of `row`) as a positive integer id.
pub fn id_field<const N: usize>(
    path: &Path,
    row: &Row<N>,
    schema: &Schema<N>,
    column: usize,
) -> Result<u32, DatasetError> {
    let value = row.values.get(column).copied().unwrap_or(f64::NAN);
    if value.fract() != 0.0 || !(1.0..=f64::from(u32::MAX)).contains(&value) {
        return Err(DatasetError::InvalidValue {
            path: path.to_path_buf(),
            line: row.line,
            column: column + 1,
            name: schema.columns.get(column).copied().unwrap_or("?"),
            value,
            reason: "expected a positive integer id",
        });
    }
    // In range and integral, so the cast is exact.
    Ok(value as u32)
}

/// Errors with [`DatasetError::Empty`] when `rows` is empty.
pub fn non_empty<T>(path: &Path, rows: Vec<T>) -> Result<Vec<T>, DatasetError> {
    if rows.is_empty() {
        Err(DatasetError::Empty { path: path.to_path_buf() })
    } else {
        Ok(rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const S3: Schema<3> = Schema { columns: ["t [s]", "v [m/s]", "w [rad/s]"], time_column: Some(0) };

    fn parse(text: &str) -> Result<Vec<Row<3>>, DatasetError> {
        parse_table(Path::new("Robot9_Odometry.dat"), text.as_bytes(), &S3)
    }

    #[test]
    fn parses_tabs_spaces_comments_and_crlf() {
        let rows = parse("# header\n1.0\t0.5  -0.1\r\n\n  2.0 0.25 0.0 # trailing\n").unwrap();
        assert_eq!(rows, vec![Row { line: 2, values: [1.0, 0.5, -0.1] }, Row { line: 4, values: [2.0, 0.25, 0.0] }]);
    }

    #[test]
    fn non_numeric_field_names_file_line_and_column() {
        let e = parse("# c\n1.0 0.5 0.1\n2.0 abc 0.1\n").unwrap_err();
        assert!(matches!(e, DatasetError::NotANumber { line: 3, column: 2, name: "v [m/s]", .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains("Robot9_Odometry.dat:3") && msg.contains("column 2") && msg.contains("abc"), "{msg}");
    }

    #[test]
    fn wrong_column_count_is_reported() {
        let e = parse("1.0 0.5 0.1\n2.0 0.5\n").unwrap_err();
        assert!(matches!(e, DatasetError::ColumnCount { line: 2, expected: 3, found: 2, .. }), "{e:?}");
        assert!(e.to_string().contains(":2:"), "{e}");
    }

    #[test]
    fn non_finite_values_are_rejected() {
        for bad in ["NaN", "inf", "-infinity"] {
            let e = parse(&format!("1.0 0.5 {bad}\n")).unwrap_err();
            assert!(matches!(e, DatasetError::NonFinite { line: 1, column: 3, .. }), "{e:?}");
        }
    }

    #[test]
    fn time_backwards_beyond_tolerance_is_an_error_within_is_clamped() {
        let rows = parse("1.0000 0 0\n0.9995 0 0\n").unwrap();
        assert_eq!(rows[1].values[0], 1.0, "a 0.5 ms step back is clamped");
        let e = parse("1.0 0 0\n2.0 0 0\n1.99 0 0\n").unwrap_err();
        assert!(matches!(e, DatasetError::TimeBackwards { line: 3, column: 1, .. }), "{e:?}");
        assert!(e.to_string().contains("Robot9_Odometry.dat:3"), "{e}");
    }

    #[test]
    fn non_utf8_line_is_reported() {
        let e = parse_table(Path::new("x.dat"), b"1 2 3\n\xff\xfe 1 2\n", &S3).unwrap_err();
        assert!(matches!(e, DatasetError::NotText { line: 2, .. }), "{e:?}");
    }

    #[test]
    fn missing_file_is_an_io_error_naming_it() {
        let e = read_table(Path::new("/nonexistent/dir/inputs.dat"), &S3).unwrap_err();
        assert!(matches!(e, DatasetError::Io { .. }));
        assert!(e.to_string().contains("/nonexistent/dir/inputs.dat"), "{e}");
    }

    #[test]
    fn ids_must_be_positive_integers() {
        let s: Schema<2> = Schema { columns: ["subject", "barcode"], time_column: None };
        let p = Path::new("Barcodes.dat");
        let rows = parse_table(p, b"1 5\n2 0\n3 2.5\n", &s).unwrap();
        assert_eq!(id_field(p, &rows[0], &s, 1).unwrap(), 5);
        assert!(matches!(id_field(p, &rows[1], &s, 1), Err(DatasetError::InvalidValue { line: 2, column: 2, .. })));
        assert!(matches!(id_field(p, &rows[2], &s, 1), Err(DatasetError::InvalidValue { line: 3, .. })));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            let _ = parse_table(Path::new("fuzz.dat"), &bytes, &S3);
        }

        #[test]
        fn numeric_looking_lines_never_panic_and_ok_means_valid(
            text in "([0-9eE.+\\-# \tnaif]{0,12}\n?){0,30}"
        ) {
            if let Ok(rows) = parse(&text) {
                let mut prev = f64::NEG_INFINITY;
                for r in &rows {
                    prop_assert!(r.values.iter().all(|v| v.is_finite()));
                    prop_assert!(r.values[0] >= prev);
                    prev = r.values[0];
                }
            }
        }
    }
}
