//! What a user wrote, made safe to put into the tool's markdown: a study's description,
//! the study file's name. Each is text, never markup: every ASCII punctuation character is
//! backslash-escaped (CommonMark lets any of them be), so `<script>`, `![x](/etc/a.png)`,
//! `# heading`, a table's `|` or a link come out as the characters typed, in the markdown
//! file as in the HTML page rendered from it. Leading spaces of a line are dropped (four
//! of them would start a code block). A shell word for the commands the reports print
//! (`mc-study sim …`) is quoted so that pasting it runs that command and nothing else.

/// `s` as markdown text that renders as exactly its characters (line breaks kept).
pub fn md_text(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + s.len() / 4);
    for (i, line) in s.lines().enumerate() {
        if i > 0 {
            out.push('\n');
        }
        for ch in line.trim_start().chars() {
            if ch.is_ascii_punctuation() {
                out.push('\\');
            }
            out.push(ch);
        }
    }
    out
}

/// `s` as one line of markdown text (a table cell, a heading): [`md_text`] with its line
/// breaks as spaces.
pub fn md_line(s: &str) -> String {
    md_text(&s.replace(['\n', '\r'], " "))
}

/// `s` as one word of a POSIX shell command: unchanged where it is made only of
/// characters no shell treats specially, else in single quotes (a `'` inside as `'\''`).
pub fn shell_word(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./=:,+@%".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}
