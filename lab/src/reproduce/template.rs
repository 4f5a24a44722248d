//! The snippets of `reproduction.md` and their `{{placeholder}}` substitution: the document's
//! sentences live in that file, the figures they quote come from the study's numbers.

use std::fmt::{Display, Write as _};
use std::sync::LazyLock;

const TEXT: &str = include_str!("reproduction.md");

/// A snippet is the text from its `@@ name` line to the next `@@` line.
static SNIPPETS: LazyLock<Vec<(String, String)>> = LazyLock::new(|| parse(TEXT));

fn parse(text: &str) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for line in text.split_inclusive('\n') {
        if let Some(name) = line.strip_prefix("@@ ") {
            out.push((name.trim().to_string(), String::new()));
        } else if let Some((_, body)) = out.last_mut() {
            // Lines before the first marker are the file's note to editors.
            body.push_str(line);
            if !line.ends_with('\n') {
                body.push('\n');
            }
        }
    }
    out
}

/// The snippet `name` with its placeholders filled, every line ended by a line break. An unknown
/// snippet or placeholder is printed as `{{name}}`, which the tests look for.
pub(super) fn fill(name: &str, values: &[(&str, &dyn Display)]) -> String {
    let Some((_, body)) = SNIPPETS.iter().find(|(n, _)| n == name) else {
        return format!("{{{{{name}}}}}");
    };
    let mut out = String::with_capacity(body.len());
    let mut rest = body.as_str();
    while let Some(open) = rest.find("{{") {
        out.push_str(&rest[..open]);
        let after = &rest[open + 2..];
        let Some(close) = after.find("}}") else {
            rest = &rest[open..];
            break;
        };
        let key = &after[..close];
        match values.iter().find(|(k, _)| *k == key) {
            Some((_, v)) => {
                let _ = write!(out, "{v}");
            }
            None => out.push_str(&rest[open..open + 2 + close + 2]),
        }
        rest = &after[close + 2..];
    }
    out.push_str(rest);
    out
}

/// [`fill`] without the last line break: a snippet printed inside a line.
pub(super) fn phrase(name: &str, values: &[(&str, &dyn Display)]) -> String {
    let mut s = fill(name, values);
    if s.ends_with('\n') {
        s.pop();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snippets_run_to_the_next_marker_and_fill_their_placeholders() {
        let parsed = parse("note\n\n@@ a\nx {{v}} y\n\n@@ b\n{{w}}{{v}}\n@@ c\nlast");
        let expected = [
            ("a", "x {{v}} y\n\n"),
            ("b", "{{w}}{{v}}\n"),
            ("c", "last\n"),
        ];
        assert_eq!(
            parsed,
            expected.map(|(n, b)| (n.to_string(), b.to_string()))
        );
        assert_eq!(
            fill("diverged", &[("seeds", &"3, 4")]),
            " (diverged: seed 3, 4)\n"
        );
        assert_eq!(phrase("diverged", &[("seeds", &7)]), " (diverged: seed 7)");
        assert_eq!(phrase("diverged", &[]), " (diverged: seed {{seeds}})");
        assert_eq!(fill("no such snippet", &[]), "{{no such snippet}}");
    }

    #[test]
    fn every_snippet_name_is_unique() {
        let mut names: Vec<&str> = SNIPPETS.iter().map(|(n, _)| n.as_str()).collect();
        let all = names.len();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), all);
        assert!(all > 20, "{all} snippets");
    }
}
