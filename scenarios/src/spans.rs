//! Source locations for TOML files: maps key paths (`vehicles[2].controls[0].steps`) to
//! line:column and back, so every error can name the file, the line and the field.
//!
//! The index is built from a `toml_edit::ImDocument`, which keeps the byte span of every key
//! and value. Serde deserialisation errors carry only a byte span; [`SpanIndex::path_at`]
//! turns that span into the key path of the innermost enclosing entry.

use std::ops::Range;
use toml_edit::{ImDocument, Item, Table, Value};

/// One key or array element of the document.
#[derive(Debug, Clone)]
struct Entry {
    path: String,
    /// Span of the key (or of the element for array elements).
    key: Range<usize>,
    /// Span of the value (or table header); may be empty for implicit tables.
    value: Option<Range<usize>>,
}

/// Key path ↔ position index of one TOML document.
#[derive(Debug, Clone)]
pub(crate) struct SpanIndex {
    text: String,
    entries: Vec<Entry>,
}

/// A 1-based line and column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct LineCol {
    pub line: usize,
    pub column: usize,
}

/// Where in a file a syntax error was found.
#[derive(Debug, Clone)]
pub(crate) struct SyntaxError {
    pub at: LineCol,
    /// The key written on the offending line, if any.
    pub near: Option<String>,
    pub message: String,
}

impl SpanIndex {
    /// Parses `text`; a syntax error comes back with its position and toml's own message
    /// (first line of the message only: the snippet toml adds is redundant with line:column).
    pub fn parse(text: &str) -> Result<Self, SyntaxError> {
        let doc = ImDocument::parse(text.to_owned()).map_err(|e| SyntaxError {
            at: line_col(text, e.span().map_or(0, |s| s.start)),
            near: key_on_line(text, line_col(text, e.span().map_or(0, |s| s.start)).line),
            message: e.message().trim().replace('\n', "; "),
        })?;
        let mut entries = Vec::new();
        walk_table(doc.as_table(), "", &mut entries);
        Ok(Self { text: text.to_owned(), entries })
    }

    /// Position of a byte offset.
    pub fn line_col(&self, offset: usize) -> LineCol {
        line_col(&self.text, offset)
    }

    /// Position of `path` (its key), or of the nearest ancestor that has one, or 1:1.
    pub fn locate(&self, path: &str) -> LineCol {
        let mut p = path;
        loop {
            if let Some(e) = self.entries.iter().find(|e| e.path == p) {
                return self.line_col(e.key.start);
            }
            match parent(p) {
                Some(q) => p = q,
                None => return LineCol { line: 1, column: 1 },
            }
        }
    }

    /// Whether the document spells out `path` itself.
    pub fn contains(&self, path: &str) -> bool {
        self.entries.iter().any(|e| e.path == path)
    }

    /// Position and key path of a serde error: the innermost key around the span, or for
    /// "missing field `x`" the table the span covers plus `x`.
    pub fn serde_location(&self, span: Option<Range<usize>>, message: &str) -> (LineCol, String) {
        let at = span.as_ref().map_or(LineCol { line: 1, column: 1 }, |s| self.line_col(s.start));
        let missing = message.strip_prefix("missing field `").and_then(|m| m.split('`').next());
        let field = match (missing, &span) {
            // the span is the table that lacks the key
            (Some(key), Some(s)) => join(self.path_enclosing(s).unwrap_or(""), key),
            (Some(key), None) => key.to_owned(),
            (None, Some(s)) => self.path_at(s.start).unwrap_or("(document)").to_owned(),
            (None, None) => "(document)".to_owned(),
        };
        (at, field)
    }

    /// The innermost entry whose value span contains all of `range` (the table a "missing
    /// field" error is about); `None` for the document root.
    pub fn path_enclosing(&self, range: &Range<usize>) -> Option<&str> {
        self.entries
            .iter()
            .filter_map(|e| {
                let v = e.value.as_ref()?;
                (v.start <= range.start && range.end <= v.end).then_some((v.end - v.start, e.path.as_str()))
            })
            .min_by(|a, b| a.0.cmp(&b.0).then(b.1.len().cmp(&a.1.len())))
            .map(|(_, p)| p)
    }

    /// The innermost entry whose key or value span contains `offset`.
    pub fn path_at(&self, offset: usize) -> Option<&str> {
        let inside = |r: &Range<usize>| r.start <= offset && offset < r.end.max(r.start + 1);
        self.entries
            .iter()
            .filter_map(|e| {
                let hit = [Some(&e.key), e.value.as_ref()]
                    .into_iter()
                    .flatten()
                    .filter(|r| inside(r))
                    .map(|r| r.end - r.start)
                    .min()?;
                Some((hit, e.path.as_str()))
            })
            // innermost = shortest containing span; on ties the longest (deepest) path
            .min_by(|a, b| a.0.cmp(&b.0).then(b.1.len().cmp(&a.1.len())))
            .map(|(_, p)| p)
    }
}

/// The key written at the start of a line (`key = ...` or `[table]`), for syntax errors.
fn key_on_line(text: &str, line: usize) -> Option<String> {
    let l = text.lines().nth(line.checked_sub(1)?)?.trim();
    let key = match l.split_once('=') {
        Some((k, _)) => k.trim(),
        None => l.trim_start_matches('[').trim_end_matches(']').trim(),
    };
    (!key.is_empty() && key.len() <= 80).then(|| key.to_owned())
}

/// The parent of a key path: `a.b[2]` → `a.b`, `a.b` → `a`, `a` → none.
fn parent(path: &str) -> Option<&str> {
    let cut = path.rfind(['.', '['])?;
    Some(&path[..cut])
}

/// Joins a key to a path.
pub(crate) fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_owned()
    } else {
        format!("{path}.{key}")
    }
}

/// 1-based line and column (in characters) of a byte offset; offsets past the end clamp.
pub(crate) fn line_col(text: &str, offset: usize) -> LineCol {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    LineCol { line, column }
}

fn walk_table(t: &Table, path: &str, out: &mut Vec<Entry>) {
    for (k, item) in t.iter() {
        let p = join(path, k);
        let key_span = t.get_key_value(k).and_then(|(key, _)| key.span());
        walk_item(item, p, key_span, out);
    }
}

fn walk_item(item: &Item, p: String, key_span: Option<Range<usize>>, out: &mut Vec<Entry>) {
    let value = item.span();
    match item {
        Item::None => {}
        Item::Value(v) => walk_value(v, p, key_span, out),
        Item::Table(t) => {
            // for `[a.b]` headers the key span sits inside the header: prefer the header
            let key = value.clone().or(key_span);
            if let Some(key) = key {
                out.push(Entry { path: p.clone(), key, value });
            }
            walk_table(t, &p, out);
        }
        Item::ArrayOfTables(a) => {
            if let Some(key) = key_span.or(value.clone()) {
                out.push(Entry { path: p.clone(), key, value: value.clone() });
            }
            for (i, t) in a.iter().enumerate() {
                let q = format!("{p}[{i}]");
                if let Some(span) = t.span() {
                    out.push(Entry { path: q.clone(), key: span.clone(), value: Some(span) });
                }
                walk_table(t, &q, out);
            }
        }
    }
}

fn walk_value(v: &Value, p: String, key_span: Option<Range<usize>>, out: &mut Vec<Entry>) {
    let value = v.span();
    if let Some(key) = key_span.or(value.clone()) {
        // an inline table or array spans its whole text; the keys inside refine it
        out.push(Entry { path: p.clone(), key, value: value.clone() });
    }
    match v {
        Value::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                walk_value(e, format!("{p}[{i}]"), None, out);
            }
        }
        Value::InlineTable(t) => {
            for (k, _) in t.iter() {
                if let Some((key, Item::Value(inner))) = t.get_key_value(k) {
                    walk_value(inner, join(&p, k), key.span(), out);
                }
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "a = 1\n[b]\nc = [1, 2, { d = 3 }]\n[[e]]\nf = 'x'\n[[e]]\nf = 'y'\ng = { h = 5 }\n";

    #[test]
    fn locates_keys_and_ancestors() {
        let ix = SpanIndex::parse(DOC).unwrap();
        assert_eq!(ix.locate("a"), LineCol { line: 1, column: 1 });
        assert_eq!(ix.locate("b.c").line, 3);
        assert_eq!(ix.locate("b.c[2].d").line, 3);
        assert_eq!(ix.locate("e[1].f").line, 7);
        assert_eq!(ix.locate("e[1].g.h").line, 8);
        // missing key: nearest ancestor
        assert_eq!(ix.locate("e[1].zzz").line, 6);
        assert_eq!(ix.locate("nothing"), LineCol { line: 1, column: 1 });
        assert!(ix.contains("e[0].f") && !ix.contains("e[0].g"));
    }

    #[test]
    fn path_at_finds_the_innermost_entry() {
        let ix = SpanIndex::parse(DOC).unwrap();
        let at = |needle: &str| DOC.find(needle).unwrap();
        assert_eq!(ix.path_at(at("3 }")), Some("b.c[2].d"));
        assert_eq!(ix.path_at(at("'y'")), Some("e[1].f"));
        assert_eq!(ix.path_at(at("5 }")), Some("e[1].g.h"));
        assert_eq!(ix.path_at(at("1\n")), Some("a"));
    }

    #[test]
    fn path_enclosing_finds_the_table() {
        let ix = SpanIndex::parse(DOC).unwrap();
        assert_eq!(ix.path_enclosing(&(0..DOC.len())), None);
        let start = DOC.find("[[e]]\nf = 'y'").unwrap();
        assert_eq!(ix.path_enclosing(&(start..start + 8)), Some("e[1]"));
        let g = DOC.find("{ h").unwrap();
        assert_eq!(ix.path_enclosing(&(g..g + 5)), Some("e[1].g"));
    }

    #[test]
    fn syntax_errors_have_a_position() {
        let e = SpanIndex::parse("a = 1\nb = = 2\n").unwrap_err();
        assert_eq!(e.at.line, 2);
        assert!(!e.message.is_empty());
    }

    #[test]
    fn line_col_counts_characters() {
        assert_eq!(line_col("ab\ncd", 4), LineCol { line: 2, column: 2 });
        assert_eq!(line_col("é\nx", 3), LineCol { line: 2, column: 1 });
        assert_eq!(line_col("abc", 99), LineCol { line: 1, column: 4 });
    }
}
