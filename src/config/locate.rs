//! Where a dotted key path (`tasks[1].params.delta_roi`) sits in the TOML text, as a 1-based
//! line and column for error messages. The spans come from `toml_edit`'s parse of the same text;
//! a path that leads nowhere (the key is absent because a default applied, or it is the key that
//! is missing) falls back to the deepest table on the way that the file does have.

use std::ops::Range;

use toml_edit::{ImDocument, Item};

/// One step of a key path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Step {
    /// A table key.
    Key(String),
    /// A 0-based array index.
    Index(usize),
}

/// Splits a dotted key path (`a.b[2].c`) into steps. Quotes around a key are dropped
/// (`reader.antenna_power_dbm."1"`); anything that is not an index inside brackets is a key.
pub(crate) fn parse_path(path: &str) -> Vec<Step> {
    let mut steps = Vec::new();
    let mut key = String::new();
    let mut chars = path.chars().peekable();
    let flush = |key: &mut String, steps: &mut Vec<Step>| {
        if !key.is_empty() {
            steps.push(Step::Key(key.trim_matches('"').to_owned()));
            key.clear();
        }
    };
    while let Some(c) = chars.next() {
        match c {
            '.' => flush(&mut key, &mut steps),
            '[' => {
                flush(&mut key, &mut steps);
                let mut digits = String::new();
                for d in chars.by_ref() {
                    if d == ']' {
                        break;
                    }
                    digits.push(d);
                }
                match digits.parse() {
                    Ok(i) => steps.push(Step::Index(i)),
                    Err(_) => steps.push(Step::Key(digits)),
                }
            }
            _ => key.push(c),
        }
    }
    flush(&mut key, &mut steps);
    steps
}

/// The byte range of the value at `path` in `doc`, or of the deepest table on the way there
/// that has a span; `None` when not even the first step is in the file.
pub(crate) fn span_of(doc: &ImDocument<&str>, path: &[Step]) -> Option<Range<usize>> {
    let mut item: &Item = doc.as_item();
    let mut best = None;
    for step in path {
        let next = match step {
            Step::Key(k) => item.get(k.as_str()),
            Step::Index(i) => item.get(*i),
        };
        match next {
            Some(n) => {
                item = n;
                if let Some(s) = n.span() {
                    best = Some(s);
                }
            }
            None => break,
        }
    }
    best
}

/// 1-based line and column (in characters) of byte `offset` in `text`.
pub(crate) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    // Back off to a character boundary, so that slicing cannot panic.
    let offset = (0..=offset)
        .rev()
        .find(|i| text.is_char_boundary(*i))
        .unwrap_or(0);
    let before = text.get(..offset).unwrap_or("");
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Line and column of the key path `path` in `text` (see [`span_of`]).
pub(crate) fn locate(doc: &ImDocument<&str>, text: &str, path: &str) -> Option<(usize, usize)> {
    span_of(doc, &parse_path(path)).map(|s| line_col(text, s.start))
}

/// The key a syntax error on 1-based `line` of `text` belongs to, as a dotted path for the
/// message (`reader.session`, `tasks[].params.delta_roi`): the key assigned at the start of
/// that line, under the last `[table]` or `[[array]]` header above it (an array of tables is
/// written `name[]`: which element is not known without a parse). `None` when the line assigns
/// nothing. For syntax errors only, when `toml_edit` could not build a document.
pub(crate) fn key_on_line(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let this = lines.get(line.checked_sub(1)?)?.trim_start();
    let (key, _) = this.split_once('=')?;
    let key = key.trim();
    if key.is_empty() || key.starts_with('#') || key.starts_with('[') {
        return None;
    }
    let table = lines[..line - 1].iter().rev().find_map(|l| {
        let l = l.trim();
        if let Some(inner) = l.strip_prefix("[[").and_then(|r| r.split_once("]]")) {
            Some(format!("{}[]", inner.0.trim()))
        } else {
            l.strip_prefix('[')
                .and_then(|r| r.split_once(']'))
                .map(|(t, _)| t.trim().to_owned())
        }
    });
    Some(match table {
        Some(t) => format!("{t}.{key}"),
        None => key.to_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_syntax_error_line_is_named_by_its_table_and_key() {
        let text = "top = 1\n[reader]\n# c\nsession = 99999999999999999999999\n[[tasks]]\n[tasks.params]\nn = 1e999x\n";
        assert_eq!(key_on_line(text, 1).as_deref(), Some("top"));
        assert_eq!(key_on_line(text, 4).as_deref(), Some("reader.session"));
        assert_eq!(key_on_line(text, 7).as_deref(), Some("tasks.params.n"));
        assert_eq!(key_on_line(text, 3), None);
        assert_eq!(key_on_line(text, 2), None);
        assert_eq!(key_on_line(text, 99), None);
        let arr = "[[tasks]]\nkind = 12345678901234567890123\n";
        assert_eq!(key_on_line(arr, 2).as_deref(), Some("tasks[].kind"));
    }

    #[test]
    fn paths_split_into_keys_and_indices() {
        assert_eq!(
            parse_path("tasks[1].params.delta_roi"),
            vec![
                Step::Key("tasks".into()),
                Step::Index(1),
                Step::Key("params".into()),
                Step::Key("delta_roi".into()),
            ]
        );
        assert_eq!(
            parse_path("reader.antenna_power_dbm.\"3\""),
            vec![
                Step::Key("reader".into()),
                Step::Key("antenna_power_dbm".into()),
                Step::Key("3".into()),
            ]
        );
        assert_eq!(parse_path(""), vec![]);
    }

    const TEXT: &str = "[reader]\naddress = \"x\"\n\n[[tasks]]\nkind = \"reads\"\n\n[[tasks]]\nkind = \"focus\"\nparams = { delta_roi = 2.0 }\n";

    #[test]
    fn a_present_key_is_found_at_its_value() {
        let doc = ImDocument::parse(TEXT).unwrap();
        assert_eq!(locate(&doc, TEXT, "reader.address"), Some((2, 11)));
        assert_eq!(locate(&doc, TEXT, "tasks[1].kind"), Some((8, 8)));
        assert_eq!(
            locate(&doc, TEXT, "tasks[1].params.delta_roi"),
            Some((9, 24))
        );
    }

    #[test]
    fn an_absent_key_falls_back_to_its_table() {
        let doc = ImDocument::parse(TEXT).unwrap();
        // tasks[0] has no params: its [[tasks]] header.
        assert_eq!(
            locate(&doc, TEXT, "tasks[0].params.samples_n"),
            Some((4, 1))
        );
        assert_eq!(locate(&doc, TEXT, "reader.session"), Some((1, 1)));
        assert_eq!(locate(&doc, TEXT, "camera.fps"), None);
    }

    #[test]
    fn columns_count_characters_not_bytes() {
        let text = "a = \"é\" # x\nb = 1\n";
        assert_eq!(line_col(text, text.find('#').unwrap()), (1, 9));
        // Inside a multi-byte character: no panic, the character's own column.
        assert_eq!(line_col(text, 6), (1, 6));
        assert_eq!(line_col(text, 10_000), (3, 1));
    }
}
