//! What a user wrote, made safe to put into the tool's markdown: a study's description,
//! the study file's name. Each is text, never markup: every character that CommonMark (with
//! tables) reads as markup is backslash-escaped, so `<script>`, `![x](/etc/a.png)`, a link,
//! `*emphasis*`, a table's `|` or an entity come out as the characters typed, in the
//! markdown file as in the HTML page rendered from it; so does what opens a block at the
//! start of a line (`#`, `>`, `-`, `+`, `=`, `1.`). Leading spaces of a line are dropped (four
//! of them would start a code block). Other punctuation stays as it is, so the markdown
//! still reads as the sentence written. A shell word for the commands the reports print
//! (`mc-study sim …`) is quoted so that pasting it runs that command and nothing else.

/// Characters that are markup anywhere in a line (`_` only where it is not inside a word:
/// `omega_n` cannot open or close emphasis).
const INLINE: &str = "\\`*_[]<>&|~!";

/// Characters that open a block at the start of a line.
const LINE_START: &str = "#>-+=";

/// `s` as markdown text that renders as exactly its characters (line breaks kept).
pub fn md_text(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + s.len() / 4);
    // CommonMark ends a line at a bare CR too; other control characters are shown as `�`.
    let s: String = s
        .replace("\r\n", "\n")
        .chars()
        .map(|c| match c {
            '\r' => '\n',
            '\n' | '\t' => c,
            c if c.is_control() => '\u{fffd}',
            c => c,
        })
        .collect();
    for (i, line) in s.lines().enumerate() {
        if i > 0 {
            out.push('\n');
        }
        let chars: Vec<char> = line.trim_start().chars().collect();
        // An ordered list's `1.` or `1)`.
        let digits = chars.iter().take_while(|c| c.is_ascii_digit()).count();
        let word = |k: Option<usize>| {
            k.and_then(|k| chars.get(k))
                .is_some_and(|c| c.is_alphanumeric())
        };
        for (k, &ch) in chars.iter().enumerate() {
            let opens_block = k == 0 && LINE_START.contains(ch)
                || k == digits && digits > 0 && (ch == '.' || ch == ')');
            let in_word = ch == '_' && word(k.checked_sub(1)) && word(Some(k + 1));
            if (INLINE.contains(ch) && !in_word) || opens_block {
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

/// A path as one word of a shell command ([`shell_word`]), `./` before a relative one that
/// starts with `-` (else the command would take it for a flag).
pub fn shell_path(p: &std::path::Path) -> String {
    let s = p.to_string_lossy();
    if s.starts_with('-') {
        shell_word(&format!("./{s}"))
    } else {
        shell_word(&s)
    }
}
