//! Study-file errors that name the file, line, column and key, and show the line.

use std::ops::Range;

/// Where a value came from: the study file, or one `--set KEY=VALUE`.
#[derive(Clone, Debug, PartialEq)]
pub enum Origin {
    File,
    Set(usize),
}

/// The sources a study was read from, to turn byte spans into lines and columns.
#[derive(Clone, Debug)]
pub struct Sources {
    pub path: String,
    pub text: String,
    /// The `--set` arguments as given, and the TOML text each was parsed as.
    pub sets: Vec<(String, String)>,
}

/// A study-file error: what is wrong, where, and what would be valid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{location}: {key}{message}{snippet}")]
pub struct StudyError {
    pub location: String,
    pub key: String,
    pub message: String,
    pub snippet: String,
    pub line: usize,
}

impl Sources {
    /// An error at `span` of the given origin, about `key` (a dotted key; may be empty).
    pub fn error(&self, origin: &Origin, span: Range<usize>, key: &str, msg: &str) -> StudyError {
        let key_part = if key.is_empty() {
            String::new()
        } else {
            format!("key `{key}`: ")
        };
        match origin {
            Origin::File => {
                let (line, col, text) = line_col(&self.text, span.start);
                // A long line (a file that is not a study: one line of megabytes) is shown
                // as the 160 characters around the error; control characters as `�`.
                let chars: Vec<char> = text
                    .chars()
                    .map(|c| {
                        if c.is_control() && c != '\t' {
                            '\u{fffd}'
                        } else {
                            c
                        }
                    })
                    .collect();
                let (text, col) = if chars.len() > 160 {
                    let from = (col - 1).saturating_sub(60).min(chars.len());
                    let to = (from + 160).min(chars.len());
                    let shown: String = chars[from..to].iter().collect();
                    let lead = if from > 0 { "…" } else { "" };
                    let tail = if to < chars.len() { "…" } else { "" };
                    (
                        format!("{lead}{shown}{tail}"),
                        col - from + lead.chars().count(),
                    )
                } else {
                    (chars.iter().collect::<String>(), col)
                };
                let text = text.as_str();
                let width = (span.end.saturating_sub(span.start))
                    .clamp(1, text.chars().count().saturating_sub(col - 1).max(1))
                    .min(160);
                let gutter = " ".repeat(line.to_string().len());
                StudyError {
                    location: format!("{}:{}:{}", self.path, line, col),
                    key: key_part,
                    message: msg.to_string(),
                    snippet: format!(
                        "\n{gutter} |\n{line} | {text}\n{gutter} | {}{}",
                        " ".repeat(col - 1),
                        "^".repeat(width)
                    ),
                    line,
                }
            }
            Origin::Set(i) => StudyError {
                location: format!("{} (--set {})", self.path, self.sets[*i].0),
                key: key_part,
                message: msg.to_string(),
                snippet: String::new(),
                line: 0,
            },
        }
    }
}

/// 1-based line and column (in characters) of byte offset `at`, and that line's text.
pub fn line_col(text: &str, at: usize) -> (usize, usize, &str) {
    let at = at.min(text.len());
    let start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    let line = text[..at].matches('\n').count() + 1;
    let col = text[start..at].chars().count() + 1;
    (line, col, &text[start..end])
}
