//! Just enough of a Rust lexer for the module graph: identifiers, `::`, punctuation and string
//! literals, with line numbers. Comments (doc comments included, so intra-doc links are not
//! dependencies), string and character literals, lifetimes and numbers never yield identifiers.

/// One token of a source file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Tok {
    Ident(String),
    /// `::`
    PathSep,
    Punct(char),
    /// A string literal's raw text (escapes not processed).
    Str(String),
}

/// A token and the 1-based line it starts on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Token {
    pub tok: Tok,
    pub line: usize,
}

struct Lexer {
    chars: Vec<char>,
    at: usize,
    line: usize,
    out: Vec<Token>,
}

/// Splits `source` into tokens.
pub fn tokenize(source: &str) -> Vec<Token> {
    let mut lexer = Lexer {
        chars: source.chars().collect(),
        at: 0,
        line: 1,
        out: Vec::new(),
    };
    while lexer.at < lexer.chars.len() {
        lexer.step();
    }
    lexer.out
}

fn is_ident_start(c: char) -> bool {
    c == '_' || c.is_alphabetic()
}

fn is_ident_char(c: char) -> bool {
    c == '_' || c.is_alphanumeric()
}

impl Lexer {
    fn peek(&self, ahead: usize) -> Option<char> {
        self.chars.get(self.at + ahead).copied()
    }

    /// Consumes one character, counting lines.
    fn bump(&mut self) -> Option<char> {
        let c = self.peek(0)?;
        self.at += 1;
        if c == '\n' {
            self.line += 1;
        }
        Some(c)
    }

    fn push(&mut self, tok: Tok, line: usize) {
        self.out.push(Token { tok, line });
    }

    fn step(&mut self) {
        let c = self.peek(0).unwrap_or(' ');
        let line = self.line;
        match c {
            c if c.is_whitespace() => {
                self.bump();
            }
            '/' if self.peek(1) == Some('/') => self.line_comment(),
            '/' if self.peek(1) == Some('*') => self.block_comment(),
            '"' => {
                let text = self.quoted();
                self.push(Tok::Str(text), line);
            }
            '\'' => self.quote_or_lifetime(),
            ':' if self.peek(1) == Some(':') => {
                self.at += 2;
                self.push(Tok::PathSep, line);
            }
            c if c.is_ascii_digit() => self.number(),
            c if is_ident_start(c) => self.ident_or_prefixed_literal(),
            c => {
                self.bump();
                self.push(Tok::Punct(c), line);
            }
        }
    }

    fn line_comment(&mut self) {
        while let Some(c) = self.peek(0) {
            if c == '\n' {
                break;
            }
            self.bump();
        }
    }

    /// `/* … */`, nested as Rust nests them.
    fn block_comment(&mut self) {
        self.at += 2;
        let mut depth = 1;
        while depth > 0 && self.at < self.chars.len() {
            if self.peek(0) == Some('/') && self.peek(1) == Some('*') {
                self.at += 2;
                depth += 1;
            } else if self.peek(0) == Some('*') && self.peek(1) == Some('/') {
                self.at += 2;
                depth -= 1;
            } else {
                self.bump();
            }
        }
    }

    /// A `"…"` literal starting at the opening quote; returns its raw text.
    fn quoted(&mut self) -> String {
        self.bump();
        let mut text = String::new();
        while let Some(c) = self.bump() {
            match c {
                '\\' => {
                    text.push(c);
                    if let Some(escaped) = self.bump() {
                        text.push(escaped);
                    }
                }
                '"' => break,
                c => text.push(c),
            }
        }
        text
    }

    /// `r"…"`, `r#"…"#` …, starting at the first `#` or quote after the `r`.
    fn raw_quoted(&mut self) -> String {
        let mut hashes = 0;
        while self.peek(0) == Some('#') {
            hashes += 1;
            self.bump();
        }
        self.bump(); // the opening quote
        let mut text = String::new();
        while let Some(c) = self.bump() {
            if c == '"' && (0..hashes).all(|k| self.peek(k) == Some('#')) {
                self.at += hashes;
                break;
            }
            text.push(c);
        }
        text
    }

    /// `'x'`, `'\n'`, `'\u{1F600}'` are characters; `'a` and `'static` are lifetimes. Neither yields
    /// an identifier.
    fn quote_or_lifetime(&mut self) {
        let line = self.line;
        if self.peek(1) == Some('\\') {
            self.at += 2;
            while let Some(c) = self.bump() {
                if c == '\'' {
                    break;
                }
            }
        } else if self.peek(2) == Some('\'') {
            self.at += 3;
        } else {
            self.bump();
            while self.peek(0).is_some_and(is_ident_char) {
                self.bump();
            }
            self.push(Tok::Punct('\''), line);
        }
    }

    /// Digits, suffixes and a fraction (`1.5e3f64`), but not the `..` of a range.
    fn number(&mut self) {
        while let Some(c) = self.peek(0) {
            let fraction = c == '.' && self.peek(1).is_some_and(|d| d.is_ascii_digit());
            if is_ident_char(c) || fraction {
                self.bump();
            } else {
                break;
            }
        }
    }

    /// An identifier (`r#` raw ones unwrapped), or a literal with a prefix: `b"…"`, `br#"…"#`,
    /// `c"…"`, `r"…"`, `b'x'`.
    fn ident_or_prefixed_literal(&mut self) {
        let line = self.line;
        let start = self.at;
        while self.peek(0).is_some_and(is_ident_char) {
            self.bump();
        }
        let word: String = self.chars[start..self.at].iter().collect();
        let next = self.peek(0);
        match (word.as_str(), next) {
            ("r", Some('#')) if self.peek(1).is_some_and(is_ident_start) => {
                self.bump();
                let raw_start = self.at;
                while self.peek(0).is_some_and(is_ident_char) {
                    self.bump();
                }
                let ident: String = self.chars[raw_start..self.at].iter().collect();
                self.push(Tok::Ident(ident), line);
            }
            ("r" | "br" | "cr", Some('#' | '"')) => {
                let text = self.raw_quoted();
                self.push(Tok::Str(text), line);
            }
            ("b" | "c", Some('"')) => {
                let text = self.quoted();
                self.push(Tok::Str(text), line);
            }
            ("b", Some('\'')) => self.quote_or_lifetime(),
            _ => self.push(Tok::Ident(word), line),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn idents(source: &str) -> Vec<String> {
        tokenize(source)
            .into_iter()
            .filter_map(|t| match t.tok {
                Tok::Ident(s) => Some(s),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn comments_strings_chars_and_lifetimes_hide_their_words() {
        let source = r####"
            // use crate::hidden1;
            /// [`crate::hidden2`]
            /* use crate::hidden3; /* nested crate::hidden4 */ still comment crate::hidden5 */
            let s = "crate::hidden6 \" crate::hidden7";
            let r = r#"crate::hidden8 "quoted" "#;
            let b = b"crate::hidden9";
            let c = 'x'; let q = '\''; let u = '\u{41}';
            fn f<'a>(x: &'a str) -> &'static str { x }
            let n = 1.5e3f64 + 0..10;
            let r#type = 1;
        "####;
        let words = idents(source);
        let mut hidden: Vec<String> = (1..=9).map(|k| format!("hidden{k}")).collect();
        hidden.extend(["e3f64", "static", "a"].map(String::from));
        for hidden in hidden {
            assert!(!words.contains(&hidden), "{hidden} leaked: {words:?}");
        }
        for shown in ["let", "s", "r", "b", "c", "q", "u", "fn", "f", "x", "str", "n", "type"] {
            assert!(words.contains(&shown.to_string()), "{shown} missing: {words:?}");
        }
    }

    #[test]
    fn path_separators_and_lines_are_kept() {
        let tokens = tokenize("use a::b;\n\nc::d");
        assert_eq!(tokens[1].tok, Tok::Ident("a".into()));
        assert_eq!(tokens[2].tok, Tok::PathSep);
        assert_eq!(tokens.last().map(|t| t.line), Some(3));
    }
}
