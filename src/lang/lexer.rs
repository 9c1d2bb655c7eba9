//! The lexer: source text to tokens.
//!
//! Line structure matters (one statement per line), so line ends are tokens; the parser ignores
//! them inside brackets. Each token records whether whitespace precedes it, because in an
//! argument list `3 -2` is two arguments and `3 - 2` is one (see `parser`).

use super::diag::{Error, Pos, WithHelp, num, quote};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Punct {
    LParen,
    RParen,
    LBracket,
    RBracket,
    LBrace,
    RBrace,
    Comma,
    Semi,
    Assign,
    Plus,
    Minus,
    Star,
    Slash,
    Caret,
    Lt,
    Le,
    Gt,
    Ge,
    EqEq,
    Ne,
    DotDot,
    DotDotEq,
    /// `:` in a reduction, `sum(k in 0..n: …)`.
    Colon,
}

impl Punct {
    pub fn text(self) -> &'static str {
        match self {
            Punct::LParen => "(",
            Punct::RParen => ")",
            Punct::LBracket => "[",
            Punct::RBracket => "]",
            Punct::LBrace => "{",
            Punct::RBrace => "}",
            Punct::Comma => ",",
            Punct::Semi => ";",
            Punct::Assign => "=",
            Punct::Plus => "+",
            Punct::Minus => "-",
            Punct::Star => "*",
            Punct::Slash => "/",
            Punct::Caret => "^",
            Punct::Lt => "<",
            Punct::Le => "<=",
            Punct::Gt => ">",
            Punct::Ge => ">=",
            Punct::EqEq => "==",
            Punct::Ne => "!=",
            Punct::DotDot => "..",
            Punct::DotDotEq => "..=",
            Punct::Colon => ":",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Tok {
    Ident(String),
    Num(f64),
    Str(String),
    Punct(Punct),
    Newline,
    Eof,
    /// Stands in for text the lexer could not read; its error is already reported.
    Error,
}

impl Tok {
    /// How the token reads in an error message.
    pub fn describe(&self) -> String {
        match self {
            Tok::Ident(s) => format!("`{}`", quote(s)),
            Tok::Num(v) => format!("the number `{}`", num(*v)),
            Tok::Str(s) => format!("the string \"{}\"", quote(s)),
            Tok::Punct(p) => format!("`{}`", p.text()),
            Tok::Newline => "the end of the line".into(),
            Tok::Eof => "the end of the file".into(),
            Tok::Error => "unreadable text".into(),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Token {
    pub tok: Tok,
    pub pos: Pos,
    /// Whitespace, a comment or the start of a line comes right before this token.
    pub space_before: bool,
}

fn is_ident_start(c: char) -> bool {
    c.is_ascii_alphabetic() || c == '_'
}
fn is_ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Splits `text` into tokens; the list always ends with `Eof`. Unreadable text becomes an
/// `Error` token plus an entry in the returned errors.
pub fn lex(text: &str, file: u32) -> (Vec<Token>, Vec<Error>) {
    let chars: Vec<char> = text
        .strip_prefix('\u{feff}')
        .unwrap_or(text)
        .chars()
        .collect();
    let mut toks = Vec::new();
    let mut errors = Vec::new();
    let (mut k, mut line, mut col) = (0usize, 1u32, 1u32);
    let mut space = true;
    while k < chars.len() {
        let c = chars[k];
        let pos = Pos { file, line, col };
        let start = k;
        let push = |toks: &mut Vec<Token>, tok: Tok, space: &mut bool| {
            toks.push(Token {
                tok,
                pos,
                space_before: *space,
            });
            *space = false;
        };
        match c {
            '\n' => {
                push(&mut toks, Tok::Newline, &mut space);
                space = true;
                k += 1;
                line += 1;
                col = 1;
                continue;
            }
            ' ' | '\t' | '\r' => {
                space = true;
                k += 1;
            }
            '#' => {
                while k < chars.len() && chars[k] != '\n' {
                    k += 1;
                }
                space = true;
            }
            '"' => {
                k += 1;
                let mut s = String::new();
                let mut ok = false;
                while k < chars.len() && chars[k] != '\n' {
                    match chars[k] {
                        '"' => {
                            ok = true;
                            k += 1;
                            break;
                        }
                        '\\' if k + 1 < chars.len() => {
                            let esc = chars[k + 1];
                            match esc {
                                '"' => s.push('"'),
                                '\\' => s.push('\\'),
                                'n' => s.push('\n'),
                                't' => s.push('\t'),
                                _ => {
                                    let at = Pos {
                                        file,
                                        line,
                                        col: col + (k - start) as u32,
                                    };
                                    errors.push(
                                        *Error::new(
                                            at,
                                            format!("unknown escape `\\{esc}` in a string"),
                                        )
                                        .with_help("the escapes are \\\" \\\\ \\n and \\t"),
                                    );
                                }
                            }
                            k += 2;
                        }
                        ch => {
                            s.push(ch);
                            k += 1;
                        }
                    }
                }
                if ok {
                    push(&mut toks, Tok::Str(s), &mut space);
                } else {
                    errors.push(
                        *Error::new(pos, "unterminated string")
                            .with_help("close the string with `\"` on the same line"),
                    );
                    push(&mut toks, Tok::Error, &mut space);
                }
            }
            c if c.is_ascii_digit()
                || (c == '.' && chars.get(k + 1).is_some_and(char::is_ascii_digit)) =>
            {
                let (tok, end) = lex_number(&chars, k);
                k = end;
                match tok {
                    Ok(tok) => push(&mut toks, tok, &mut space),
                    Err((text, why)) => {
                        errors.push(
                            *Error::new(pos, format!("bad number `{}`", quote(&text)))
                                .with_help(why),
                        );
                        push(&mut toks, Tok::Error, &mut space);
                    }
                }
            }
            c if is_ident_start(c) => {
                while k < chars.len() && is_ident_char(chars[k]) {
                    k += 1;
                }
                push(
                    &mut toks,
                    Tok::Ident(chars[start..k].iter().collect()),
                    &mut space,
                );
            }
            _ => {
                let next = chars.get(k + 1).copied();
                let next2 = chars.get(k + 2).copied();
                let (p, n) = match (c, next) {
                    ('.', Some('.')) if next2 == Some('=') => (Some(Punct::DotDotEq), 3),
                    ('.', Some('.')) => (Some(Punct::DotDot), 2),
                    ('<', Some('=')) => (Some(Punct::Le), 2),
                    ('>', Some('=')) => (Some(Punct::Ge), 2),
                    ('=', Some('=')) => (Some(Punct::EqEq), 2),
                    ('!', Some('=')) => (Some(Punct::Ne), 2),
                    ('(', _) => (Some(Punct::LParen), 1),
                    (')', _) => (Some(Punct::RParen), 1),
                    ('[', _) => (Some(Punct::LBracket), 1),
                    (']', _) => (Some(Punct::RBracket), 1),
                    ('{', _) => (Some(Punct::LBrace), 1),
                    ('}', _) => (Some(Punct::RBrace), 1),
                    (',', _) => (Some(Punct::Comma), 1),
                    (';', _) => (Some(Punct::Semi), 1),
                    (':', _) => (Some(Punct::Colon), 1),
                    ('=', _) => (Some(Punct::Assign), 1),
                    ('+', _) => (Some(Punct::Plus), 1),
                    ('-', _) => (Some(Punct::Minus), 1),
                    ('*', _) => (Some(Punct::Star), 1),
                    ('/', _) => (Some(Punct::Slash), 1),
                    ('^', _) => (Some(Punct::Caret), 1),
                    ('<', _) => (Some(Punct::Lt), 1),
                    ('>', _) => (Some(Punct::Gt), 1),
                    _ => (None, 1),
                };
                k += n;
                match p {
                    Some(p) => push(&mut toks, Tok::Punct(p), &mut space),
                    None => {
                        let help = match c {
                            '!' => "write `not x`, or `x != y` for inequality",
                            '&' | '|' => "write `and` / `or`",
                            '%' => "there is no remainder operator; use `x - m * floor(x / m)`",
                            '\\' => "statements continue over several lines only inside brackets",
                            '\'' => "strings are written in double quotes: \"out.png\"",
                            _ => "remove it (comments start with `#`)",
                        };
                        errors.push(
                            *Error::new(
                                pos,
                                format!("unexpected character `{}`", c.escape_default()),
                            )
                            .with_help(help),
                        );
                        push(&mut toks, Tok::Error, &mut space);
                    }
                }
            }
        }
        col += (k - start) as u32;
    }
    toks.push(Token {
        tok: Tok::Eof,
        pos: Pos { file, line, col },
        space_before: true,
    });
    (toks, errors)
}

/// Reads a number starting at `k`: digits, an optional fraction, an optional exponent. `1d`,
/// `2d` and `3d` are words (texture dimensions), not bad numbers. Returns the token or the bad
/// text with a hint, and where scanning stopped.
fn lex_number(chars: &[char], start: usize) -> (Result<Tok, (String, &'static str)>, usize) {
    let digits = |mut k: usize| {
        while k < chars.len() && chars[k].is_ascii_digit() {
            k += 1;
        }
        k
    };
    let at = |k: usize| chars.get(k).copied();
    let mut k = digits(start);
    if at(k) == Some('.') && at(k + 1).is_some_and(|c| c.is_ascii_digit()) {
        k = digits(k + 1);
    }
    if matches!(at(k), Some('e' | 'E')) {
        let sign = usize::from(matches!(at(k + 1), Some('+' | '-')));
        if at(k + 1 + sign).is_some_and(|c| c.is_ascii_digit()) {
            k = digits(k + 1 + sign);
        }
    }
    // A texture dimension word: a single digit 1-3 followed by `d` and nothing word-like.
    if k == start + 1
        && matches!(chars[start], '1' | '2' | '3')
        && at(k) == Some('d')
        && !at(k + 1).is_some_and(is_ident_char)
    {
        return (Ok(Tok::Ident(format!("{}d", chars[start]))), k + 1);
    }
    let glued = |k: usize| {
        at(k).is_some_and(is_ident_char)
            || (at(k) == Some('.') && at(k + 1).is_some_and(|c| c.is_ascii_digit()))
    };
    if glued(k) {
        // Swallow the whole run so one typo gives one error.
        while glued(k) || (at(k) == Some('.') && at(k + 1) != Some('.')) {
            k += 1;
        }
        let text: String = chars[start..k].iter().collect();
        let why = if text.starts_with("0x") || text.starts_with("0X") {
            "numbers are decimal, e.g. 255 or 1.5e-3"
        } else {
            "a number is digits with an optional fraction and exponent, e.g. 3, 0.25, 1e-3; put a space between a number and a name"
        };
        return (Err((text, why)), k);
    }
    let text: String = chars[start..k].iter().collect();
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => (Ok(Tok::Num(v)), k),
        _ => (Err((text, "the number is too large for a 64-bit float")), k),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kinds(src: &str) -> Vec<Tok> {
        let (toks, errs) = lex(src, 0);
        assert!(errs.is_empty(), "{errs:?}");
        toks.into_iter().map(|t| t.tok).collect()
    }

    #[test]
    fn numbers_words_and_operators() {
        use Punct::*;
        assert_eq!(
            kinds("a = 1.5e-3 .5 2d x<=y"),
            vec![
                Tok::Ident("a".into()),
                Tok::Punct(Assign),
                Tok::Num(1.5e-3),
                Tok::Num(0.5),
                Tok::Ident("2d".into()),
                Tok::Ident("x".into()),
                Tok::Punct(Le),
                Tok::Ident("y".into()),
                Tok::Eof
            ]
        );
        assert_eq!(
            kinds("0..8")[..3],
            [Tok::Num(0.0), Tok::Punct(DotDot), Tok::Num(8.0)]
        );
        assert_eq!(kinds("0..=8")[1], Tok::Punct(DotDotEq));
    }

    #[test]
    fn debug_printed_floats_read_back_exactly() {
        for v in [0.1, 1e-7, 1e16, 1.5e300, 123456.789, 5e-324] {
            assert_eq!(kinds(&format!("{v:?}"))[0], Tok::Num(v));
        }
    }

    #[test]
    fn positions_comments_and_spacing() {
        let (toks, _) = lex("draw h  # comment\n  copy -1", 0);
        assert_eq!(
            toks[0].pos,
            Pos {
                file: 0,
                line: 1,
                col: 1
            }
        );
        assert_eq!(
            toks[1].pos,
            Pos {
                file: 0,
                line: 1,
                col: 6
            }
        );
        assert_eq!(toks[2].tok, Tok::Newline);
        assert_eq!(
            toks[3].pos,
            Pos {
                file: 0,
                line: 2,
                col: 3
            }
        );
        assert!(
            toks[4].space_before && !toks[5].space_before,
            "`-1`: space before `-`, none before `1`"
        );
    }

    #[test]
    fn lexical_errors_are_located() {
        let (toks, errs) = lex("x = 1.2.3 + \"abc\n@", 0);
        assert_eq!(errs.len(), 3);
        assert_eq!(
            (errs[0].pos.col, errs[0].msg.as_str()),
            (5, "bad number `1.2.3`")
        );
        assert_eq!(
            (errs[1].pos.line, errs[1].pos.col, errs[1].msg.as_str()),
            (1, 13, "unterminated string")
        );
        assert_eq!((errs[2].pos.line, errs[2].pos.col), (2, 1));
        assert!(toks.iter().filter(|t| t.tok == Tok::Error).count() == 3);
        let (_, errs) = lex("12abc 0x10 1e999", 0);
        assert_eq!(errs.len(), 3);
        assert!(errs[2].help.as_deref().unwrap().contains("too large"));
    }

    #[test]
    fn strings_with_escapes() {
        assert_eq!(kinds(r#""a\"b\\c""#)[0], Tok::Str("a\"b\\c".into()));
    }
}
