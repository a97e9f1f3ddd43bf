//! The exact prefix text form of a tree, DEAP-style: `add(mul(0.5, x2), x3)`. Variables are `x<index>`,
//! constants are written with Rust's shortest round-trip formatting, so `Display` then `FromStr` gives back
//! the same tree bit for bit. Used for hand-written trees (tests, fixtures) and lossless logs; the readable
//! infix form is in [`super::formula`].

use std::fmt;
use std::str::FromStr;

use super::node::{Node, Tree, TreeError};

/// Why a prefix text is not a tree.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParseTreeError {
    /// Input ended where a subtree, `(`, `,` or `)` was expected.
    #[error("unexpected end of input at byte {at}: expected {expected}")]
    UnexpectedEnd {
        /// Byte offset of the end.
        at: usize,
        /// What was expected.
        expected: &'static str,
    },
    /// A character that cannot start or continue the expected token.
    #[error("unexpected {found:?} at byte {at}: expected {expected}")]
    Unexpected {
        /// Byte offset of the character.
        at: usize,
        /// The character found.
        found: char,
        /// What was expected.
        expected: &'static str,
    },
    /// A name that is neither a function nor a variable `x<index>`.
    #[error("unknown name {name:?} at byte {at} (functions: add sub mul div if exp log sin; variables: x0, x1, …)")]
    UnknownName {
        /// Byte offset of the name.
        at: usize,
        /// The name.
        name: String,
    },
    /// A number that does not parse as a finite f64.
    #[error("bad constant {text:?} at byte {at}")]
    BadConstant {
        /// Byte offset of the number.
        at: usize,
        /// Its text.
        text: String,
    },
    /// A function called with the wrong number of arguments.
    #[error("{name} at byte {at} takes {expected} argument(s), got {got}")]
    WrongArity {
        /// Byte offset of the function name.
        at: usize,
        /// The function's name.
        name: &'static str,
        /// Its arity.
        expected: usize,
        /// Arguments given.
        got: usize,
    },
    /// Text after the complete tree.
    #[error("trailing text at byte {at}")]
    Trailing {
        /// Byte offset of the first extra character.
        at: usize,
    },
    /// The parsed nodes are not a valid tree (e.g. too high).
    #[error(transparent)]
    Tree(#[from] TreeError),
}

impl fmt::Display for Tree {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_prefix(self.nodes(), 0, f).map(|_| ())
    }
}

/// Writes the subtree at `at`, returning the index after it.
fn write_prefix(nodes: &[Node], at: usize, f: &mut fmt::Formatter<'_>) -> Result<usize, fmt::Error> {
    match nodes[at] {
        Node::Var(i) => {
            write!(f, "x{i}")?;
            Ok(at + 1)
        }
        Node::Const(c) => {
            // Debug formatting is the shortest round-trip form and switches to exponents for huge/tiny values.
            write!(f, "{c:?}")?;
            Ok(at + 1)
        }
        op => {
            write!(f, "{}(", op.name().unwrap_or("?"))?;
            let mut next = at + 1;
            for k in 0..op.arity() {
                if k > 0 {
                    f.write_str(", ")?;
                }
                next = write_prefix(nodes, next, f)?;
            }
            f.write_str(")")?;
            Ok(next)
        }
    }
}

impl FromStr for Tree {
    type Err = ParseTreeError;

    fn from_str(text: &str) -> Result<Tree, ParseTreeError> {
        let mut p = Parser {
            text,
            pos: 0,
            nodes: Vec::new(),
            depth: 0,
        };
        p.subtree()?;
        p.skip_ws();
        if p.pos < text.len() {
            return Err(ParseTreeError::Trailing { at: p.pos });
        }
        Ok(Tree::new(p.nodes)?)
    }
}

/// A recursive-descent parser over the prefix grammar `tree := name '(' tree (',' tree)* ')' | x<n> | number`.
struct Parser<'a> {
    text: &'a str,
    pos: usize,
    nodes: Vec<Node>,
    depth: u32,
}

impl Parser<'_> {
    fn skip_ws(&mut self) {
        while let Some(c) = self.peek() {
            if !c.is_whitespace() {
                break;
            }
            self.pos += c.len_utf8();
        }
    }

    fn peek(&self) -> Option<char> {
        self.text[self.pos..].chars().next()
    }

    fn expect(&mut self, want: char, expected: &'static str) -> Result<(), ParseTreeError> {
        self.skip_ws();
        match self.peek() {
            Some(c) if c == want => {
                self.pos += 1;
                Ok(())
            }
            Some(found) => Err(ParseTreeError::Unexpected {
                at: self.pos,
                found,
                expected,
            }),
            None => Err(ParseTreeError::UnexpectedEnd { at: self.pos, expected }),
        }
    }

    fn take_while(&mut self, keep: impl Fn(char) -> bool) -> &str {
        let start = self.pos;
        while let Some(c) = self.peek() {
            if !keep(c) {
                break;
            }
            self.pos += c.len_utf8();
        }
        &self.text[start..self.pos]
    }

    fn subtree(&mut self) -> Result<(), ParseTreeError> {
        self.skip_ws();
        let at = self.pos;
        // Deeper nesting than any valid tree can only be an error; stop before the recursion gets deep.
        self.depth += 1;
        if self.depth > super::node::HARD_MAX_HEIGHT + 1 {
            return Err(TreeError::TooHigh { height: self.depth - 1 }.into());
        }
        let result = match self.peek() {
            None => Err(ParseTreeError::UnexpectedEnd {
                at,
                expected: "a subtree",
            }),
            Some(c) if c.is_ascii_alphabetic() => self.named(at),
            Some(c) if c.is_ascii_digit() || c == '-' || c == '+' || c == '.' => self.number(at),
            Some(found) => Err(ParseTreeError::Unexpected {
                at,
                found,
                expected: "a subtree",
            }),
        };
        self.depth -= 1;
        result
    }

    fn number(&mut self, at: usize) -> Result<(), ParseTreeError> {
        let text = self.take_while(|c| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '+' | '-'));
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => {
                self.nodes.push(Node::Const(v));
                Ok(())
            }
            _ => Err(ParseTreeError::BadConstant {
                at,
                text: text.to_string(),
            }),
        }
    }

    fn named(&mut self, at: usize) -> Result<(), ParseTreeError> {
        let name = self.take_while(|c| c.is_ascii_alphanumeric() || c == '_').to_string();
        if let Some(op) = Node::from_name(&name) {
            self.nodes.push(op);
            self.expect('(', "'('")?;
            let expected = op.arity();
            let mut got = 0usize;
            loop {
                self.subtree()?;
                got += 1;
                self.skip_ws();
                match self.peek() {
                    Some(',') => self.pos += 1,
                    Some(')') => {
                        self.pos += 1;
                        break;
                    }
                    Some(found) => {
                        return Err(ParseTreeError::Unexpected {
                            at: self.pos,
                            found,
                            expected: "',' or ')'",
                        });
                    }
                    None => {
                        return Err(ParseTreeError::UnexpectedEnd {
                            at: self.pos,
                            expected: "',' or ')'",
                        });
                    }
                }
            }
            if got != expected {
                let name = op.name().unwrap_or("?");
                return Err(ParseTreeError::WrongArity {
                    at,
                    name,
                    expected,
                    got,
                });
            }
            return Ok(());
        }
        let index = name.strip_prefix('x').and_then(|d| {
            // `x01` is refused so that each variable has one spelling.
            if d.is_empty() || (d.len() > 1 && d.starts_with('0')) {
                None
            } else {
                d.parse::<u16>().ok()
            }
        });
        match index {
            Some(i) => {
                self.nodes.push(Node::Var(i));
                Ok(())
            }
            None => Err(ParseTreeError::UnknownName { at, name }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_text_round_trips_exactly() {
        for text in [
            "x0",
            "-0.0",
            "add(x0, 0.1)",
            "if(x1, exp(x0), log(sin(div(x2, 1e-7))))",
            "mul(1e300, x65535)",
        ] {
            let t: Tree = text.parse().unwrap();
            assert_eq!(t.to_string(), text);
            assert_eq!(t.to_string().parse::<Tree>().unwrap(), t);
        }
        let c = 0.1 + 0.2; // Not 0.3: the text must keep every bit.
        let t = Tree::new(vec![Node::Const(c)]).unwrap();
        assert_eq!(t.to_string().parse::<Tree>().unwrap(), t);
        // Whitespace is free.
        assert_eq!(
            " add ( x0 ,1 ) ".parse::<Tree>().unwrap(),
            "add(x0, 1.0)".parse().unwrap()
        );
    }

    #[test]
    fn bad_text_names_the_problem() {
        let check = |text: &str, expect: ParseTreeError| assert_eq!(text.parse::<Tree>(), Err(expect), "{text}");
        check(
            "",
            ParseTreeError::UnexpectedEnd {
                at: 0,
                expected: "a subtree",
            },
        );
        check(
            "add(x0)",
            ParseTreeError::WrongArity {
                at: 0,
                name: "add",
                expected: 2,
                got: 1,
            },
        );
        check(
            "sin(x0, x1)",
            ParseTreeError::WrongArity {
                at: 0,
                name: "sin",
                expected: 1,
                got: 2,
            },
        );
        check(
            "pow(x0, 2)",
            ParseTreeError::UnknownName {
                at: 0,
                name: "pow".into(),
            },
        );
        check(
            "add(x01, 2)",
            ParseTreeError::UnknownName {
                at: 4,
                name: "x01".into(),
            },
        );
        check(
            "x65536",
            ParseTreeError::UnknownName {
                at: 0,
                name: "x65536".into(),
            },
        );
        check(
            "add(x0, 1e999)",
            ParseTreeError::BadConstant {
                at: 8,
                text: "1e999".into(),
            },
        );
        check(
            "add(x0, inf)",
            ParseTreeError::UnknownName {
                at: 8,
                name: "inf".into(),
            },
        );
        check("x0 x1", ParseTreeError::Trailing { at: 3 });
        check(
            "add(x0, 1",
            ParseTreeError::UnexpectedEnd {
                at: 9,
                expected: "',' or ')'",
            },
        );
        check(
            "add x0",
            ParseTreeError::Unexpected {
                at: 4,
                found: 'x',
                expected: "'('",
            },
        );
        let deep = "sin(".repeat(150) + "x0" + &")".repeat(150);
        assert!(matches!(
            deep.parse::<Tree>(),
            Err(ParseTreeError::Tree(TreeError::TooHigh { .. }))
        ));
    }
}
