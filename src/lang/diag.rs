//! Diagnostics: located errors with a source excerpt, a caret and a help line.
//!
//! Inside the front end an error is a [`Error`] at a [`Pos`] (file index, line, column). When
//! compilation ends, each one becomes a public [`Diagnostic`] carrying the file's path and the
//! offending source line, so it can be rendered without the source at hand.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A position in one of the compilation's source files: 1-based line and column (in characters).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub(crate) struct Pos {
    /// Index into the expander's file table (0 is the main program).
    pub file: u32,
    pub line: u32,
    pub col: u32,
}

/// An error found while lexing, parsing or expanding.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Error {
    pub pos: Pos,
    pub msg: String,
    pub help: Option<String>,
    /// Set for errors that stand in for one already reported (a lexer error token reaching the
    /// parser); they stop the statement but are not shown twice.
    pub silent: bool,
}

pub(crate) type Res<T> = Result<T, Box<Error>>;

impl Error {
    pub fn new(pos: Pos, msg: impl Into<String>) -> Box<Error> {
        Box::new(Error {
            pos,
            msg: msg.into(),
            help: None,
            silent: false,
        })
    }
    pub fn silent(pos: Pos) -> Box<Error> {
        Box::new(Error {
            pos,
            msg: String::new(),
            help: None,
            silent: true,
        })
    }
}

/// Adds a help line to a boxed error, builder style: `Error::new(..).with_help(..)`.
pub(crate) trait WithHelp {
    fn with_help(self, help: impl Into<String>) -> Self;
}
impl WithHelp for Box<Error> {
    fn with_help(mut self, help: impl Into<String>) -> Self {
        self.help = Some(help.into());
        self
    }
}

/// One source file of a compilation: the main program or a `use`d file.
pub(crate) struct SourceFile {
    /// The path the file was read from (for `use` resolution and diagnostics).
    pub path: PathBuf,
    /// The same path as text, shared by every instruction span from this file.
    pub name: Arc<str>,
    pub text: String,
    /// Byte offset where each line starts.
    line_starts: Vec<usize>,
}

impl SourceFile {
    pub fn new(path: &Path, text: String) -> SourceFile {
        let mut line_starts = vec![0];
        line_starts.extend(text.match_indices('\n').map(|(k, _)| k + 1));
        SourceFile {
            path: path.to_path_buf(),
            name: Arc::from(path.display().to_string()),
            text,
            line_starts,
        }
    }

    /// The text of 1-based line `line`, without its line ending ("" past the end).
    pub fn line_text(&self, line: u32) -> &str {
        let Some(&start) = self.line_starts.get((line as usize).wrapping_sub(1)) else {
            return "";
        };
        let end = self
            .line_starts
            .get(line as usize)
            .copied()
            .unwrap_or(self.text.len());
        self.text[start..end].trim_end_matches(['\n', '\r'])
    }
}

/// A located compile error, ready to print.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Diagnostic {
    pub file: PathBuf,
    /// 1-based line.
    pub line: u32,
    /// 1-based column, in characters.
    pub col: u32,
    pub message: String,
    /// How to fix it.
    pub help: Option<String>,
    /// The offending line of source (empty when there is none, e.g. an unreadable file).
    pub source_line: String,
}

/// All errors of one compilation, in the order they were found (syntax errors first).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Diagnostics(pub Vec<Diagnostic>);

impl Diagnostics {
    /// The first (most relevant) diagnostic.
    pub fn first(&self) -> Option<&Diagnostic> {
        self.0.first()
    }
}

impl Diagnostic {
    pub(crate) fn from_error(e: &Error, files: &[SourceFile]) -> Diagnostic {
        let (file, source_line) = match files.get(e.pos.file as usize) {
            Some(f) => (f.path.clone(), f.line_text(e.pos.line).to_string()),
            None => (PathBuf::new(), String::new()),
        };
        Diagnostic {
            file,
            line: e.pos.line.max(1),
            col: e.pos.col.max(1),
            message: e.msg.clone(),
            help: e.help.clone(),
            source_line,
        }
    }
}

/// How many characters the caret under column `col` should span: the whole word, number or
/// string that starts there, else one character.
fn caret_width(line: &[char], col: usize) -> usize {
    let Some(&first) = line.get(col) else {
        return 1;
    };
    let word = |c: char| c.is_alphanumeric() || c == '_' || c == '.';
    let n = if first == '"' {
        line[col + 1..]
            .iter()
            .position(|&c| c == '"')
            .map_or(line.len() - col, |k| k + 2)
    } else if word(first) {
        line[col..].iter().take_while(|&&c| word(c)).count()
    } else if col + 1 < line.len()
        && matches!(
            (first, line[col + 1]),
            ('.', '.') | ('<' | '>' | '=' | '!', '=')
        )
    {
        2
    } else {
        1
    };
    n.max(1)
}

impl fmt::Display for Diagnostic {
    /// rustc-style: `error: …`, `--> file:line:col`, the source line, a caret, `= help: …`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let num = self.line.to_string();
        let pad = " ".repeat(num.len());
        writeln!(f, "error: {}", self.message)?;
        write!(
            f,
            "{pad}--> {}:{}:{}",
            self.file.display(),
            self.line,
            self.col
        )?;
        if !self.source_line.is_empty() {
            // Tabs would misplace the caret; show them as single spaces.
            let chars: Vec<char> = self
                .source_line
                .chars()
                .map(|c| if c == '\t' { ' ' } else { c })
                .collect();
            let col0 = (self.col as usize - 1).min(chars.len());
            let text: String = chars.iter().collect();
            write!(
                f,
                "\n{pad} |\n{num} | {}\n{pad} | {}{}",
                text.trim_end(),
                " ".repeat(col0),
                "^".repeat(caret_width(&chars, col0))
            )?;
        }
        if let Some(help) = &self.help {
            write!(f, "\n{pad} = help: {help}")?;
        }
        Ok(())
    }
}

impl fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, d) in self.0.iter().enumerate() {
            if k > 0 {
                f.write_str("\n\n")?;
            }
            write!(f, "{d}")?;
        }
        if self.0.len() > 1 {
            write!(f, "\n\nerror: {} errors", self.0.len())?;
        }
        Ok(())
    }
}

impl std::error::Error for Diagnostic {}
impl std::error::Error for Diagnostics {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_like_rustc_with_caret_under_the_word() {
        let d = Diagnostic {
            file: "prog.pipe".into(),
            line: 12,
            col: 25,
            message: "unknown table `sq2`".into(),
            help: Some("tables defined so far: sq".into()),
            source_line: "color_table color_table sq2".into(),
        };
        let text = d.to_string();
        let expected = "error: unknown table `sq2`\n  --> prog.pipe:12:25\n   |\n12 | color_table color_table sq2\n   |                         ^^^\n   = help: tables defined so far: sq";
        assert_eq!(text, expected);
    }

    #[test]
    fn caret_spans_strings_and_two_char_operators() {
        let chars: Vec<char> = r#"load "a b.png" x"#.chars().collect();
        assert_eq!(caret_width(&chars, 5), 9);
        let chars: Vec<char> = "a <= b".chars().collect();
        assert_eq!(caret_width(&chars, 2), 2);
        assert_eq!(caret_width(&chars, 40), 1);
    }

    #[test]
    fn line_text_handles_crlf_and_out_of_range() {
        let f = SourceFile::new(Path::new("x"), "a\r\nbb\nccc".into());
        assert_eq!(f.line_text(1), "a");
        assert_eq!(f.line_text(2), "bb");
        assert_eq!(f.line_text(3), "ccc");
        assert_eq!(f.line_text(4), "");
        assert_eq!(f.line_text(0), "");
    }
}
