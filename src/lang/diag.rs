//! Diagnostics: located errors with a source excerpt, a caret and a help line.
//!
//! Inside the front end an error is a [`Error`] at a [`Pos`] (file index, line, column). When
//! compilation ends, each one becomes a public [`Diagnostic`] carrying the file's path and the
//! offending source line, so it can be rendered without the source at hand.
//!
//! Why not a diagnostics crate (codespan-reporting, ariadne, miette): they render from a file
//! database — the whole source at hand when the error is printed, byte ranges into it — and
//! print the whole source line. Here a [`Diagnostic`] is self-contained (path, line, column,
//! the one line, help), so the same value prints as text, serialises as `--json`'s error object
//! and outlives the compile; a long line (a generated 1 MiB one-line program) is shown as a
//! window around the caret instead of a megabyte; an error in a `--set` override is rendered
//! against the override, which is in no file. The renderer is the ~80 lines of `Display` below,
//! in rustc's layout (tested: caret under the word, windows, CRLF).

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
    /// For an error at [`COMMAND_LINE`]: the override's param.
    pub command_line: Option<String>,
}

pub(crate) type Res<T> = Result<T, Box<Error>>;

/// The file index of errors in command-line overrides ([`Error::command_line`]).
pub(crate) const COMMAND_LINE: u32 = u32::MAX;

impl Error {
    pub fn new(pos: Pos, msg: impl Into<String>) -> Box<Error> {
        Box::new(Error {
            pos,
            msg: msg.into(),
            help: None,
            silent: false,
            command_line: None,
        })
    }

    /// An error in the command-line override of `param`.
    pub fn in_override(param: &str, msg: impl Into<String>) -> Box<Error> {
        Box::new(Error {
            pos: Pos {
                file: COMMAND_LINE,
                line: 0,
                col: 0,
            },
            msg: msg.into(),
            help: None,
            silent: false,
            command_line: Some(param.to_string()),
        })
    }
    pub fn silent(pos: Pos) -> Box<Error> {
        Box::new(Error {
            pos,
            msg: String::new(),
            help: None,
            silent: true,
            command_line: None,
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
    /// Set when the error is in a command-line override (`--set`, the frame time of
    /// `--frames`), not in the source: the param it names. Such a diagnostic has no location;
    /// the command line names the flag ([`Diagnostic::for_flag`]).
    pub command_line: Option<String>,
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
        if let (COMMAND_LINE, Some(param)) = (e.pos.file, &e.command_line) {
            let param = param.clone();
            return Diagnostic {
                file: PathBuf::new(),
                line: 0,
                col: 0,
                message: e.msg.clone(),
                help: e.help.clone(),
                source_line: String::new(),
                command_line: Some(param),
            };
        }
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
            command_line: None,
        }
    }

    /// The diagnostic of a command-line override, its message prefixed with the flag that gave
    /// it (`--set size=abc`, `--frames 3`).
    pub fn for_flag(mut self, flag: &str) -> Diagnostic {
        self.message = format!("{flag}: {}", self.message);
        self
    }
}

/// Most characters of a source line a diagnostic shows.
const WINDOW: usize = 80;

/// `text` for quoting in a message: at most [`QUOTE`] characters, cut with `…`.
pub fn quote(text: &str) -> String {
    if text.chars().count() <= QUOTE {
        text.to_string()
    } else {
        let mut s: String = text.chars().take(QUOTE - 1).collect();
        s.push('…');
        s
    }
}

/// A number as a message prints it: the shortest text that reads back as `v`, in exponent
/// form when it is very small or very large (`1e-300`, not 300 zeros).
pub use crate::vm::print::fmt_num as num;

/// Most characters of offending text a message quotes.
pub const QUOTE: usize = 60;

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
        if self.command_line.is_some() {
            write!(f, "error: {}", self.message)?;
            if let Some(help) = &self.help {
                write!(f, "\n  = help: {help}")?;
            }
            return Ok(());
        }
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
            // A long line is shown as a window of WINDOW characters around the caret, with
            // `…` where it is cut.
            let (start, end) = if chars.len() <= WINDOW {
                (0, chars.len())
            } else {
                let start = col0.saturating_sub(WINDOW / 3).min(chars.len() - WINDOW);
                (start, start + WINDOW)
            };
            let text: String = chars[start..end].iter().collect();
            let (open, close) = (
                if start > 0 { "…" } else { "" },
                if end < chars.len() { "…" } else { "" },
            );
            let caret = caret_width(&chars, col0).min(end.saturating_sub(col0).max(1));
            write!(
                f,
                "\n{pad} |\n{num} | {open}{}{close}\n{pad} | {}{}",
                if close.is_empty() {
                    text.trim_end()
                } else {
                    &text
                },
                " ".repeat(col0 - start + open.chars().count()),
                "^".repeat(caret)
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
            command_line: None,
        };
        let text = d.to_string();
        let expected = "error: unknown table `sq2`\n  --> prog.pipe:12:25\n   |\n12 | color_table color_table sq2\n   |                         ^^^\n   = help: tables defined so far: sq";
        assert_eq!(text, expected);
    }

    #[test]
    fn a_long_line_is_shown_as_a_window_around_the_caret() {
        let line = format!("let x = {}y{}", "1+".repeat(5000), "+1".repeat(5000));
        let col = line.find('y').unwrap() as u32 + 1;
        let d = Diagnostic {
            file: "p.pipe".into(),
            line: 1,
            col,
            message: "unknown name `y`".into(),
            help: None,
            source_line: line,
            command_line: None,
        };
        let text = d.to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[3].chars().count() < 100, "{}", lines[3]);
        assert!(
            lines[3].starts_with("1 | …") && lines[3].ends_with('…'),
            "{}",
            lines[3]
        );
        // The caret is under the `y`.
        let caret = lines[4].find('^').unwrap();
        let shown: Vec<char> = lines[3].chars().collect();
        let under = lines[4][..caret].chars().count();
        assert_eq!(shown[under], 'y', "{text}");
        assert_eq!(quote(&"x".repeat(1000)).chars().count(), QUOTE);
        assert_eq!(quote("abc"), "abc");
        assert_eq!(num(1e-300), "1e-300");
        assert_eq!(num(-2.5e20), "-2.5e20");
        assert_eq!(num(3.0), "3");
        assert_eq!(num(0.25), "0.25");
        assert_eq!(num(f64::INFINITY), "inf");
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
