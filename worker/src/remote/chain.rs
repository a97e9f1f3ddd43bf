//! One-line text of an error and its causes. tonic's transport errors hide the useful part (the OS error)
//! in their sources, and several layers repeat the same words (`tcp connect error: tcp connect error`), so
//! the chain is joined with `: ` leaving out every cause whose text its parent already says.

use std::error::Error;

/// The error and its causes on one line, each text said once: a cause whose text is contained in the part
/// before it is dropped, and a cause that extends that part (starts with it) replaces it.
pub fn error_chain(e: &dyn Error) -> String {
    let mut texts = vec![e.to_string()];
    let mut cur = e.source();
    while let Some(c) = cur {
        texts.push(c.to_string());
        cur = c.source();
    }
    join_texts(texts)
}

/// Joins the texts of a chain, outermost first, without repeating what a parent already says.
fn join_texts(texts: Vec<String>) -> String {
    let mut parts: Vec<String> = Vec::new();
    for text in texts {
        let text = text.trim().to_string();
        if text.is_empty() {
            continue;
        }
        match parts.last_mut() {
            Some(last) if last.contains(&text) => {}
            Some(last) if text.starts_with(last.as_str()) => *last = text,
            _ => parts.push(text),
        }
    }
    parts.join(": ")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error with a fixed text and an optional source.
    #[derive(Debug)]
    struct Layer(&'static str, Option<Box<Layer>>);

    impl std::fmt::Display for Layer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(self.0)
        }
    }

    impl Error for Layer {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            self.1.as_deref().map(|l| l as &(dyn Error + 'static))
        }
    }

    fn chain(texts: &[&'static str]) -> Layer {
        let mut inner: Option<Box<Layer>> = None;
        for t in texts.iter().rev() {
            inner = Some(Box::new(Layer(t, inner)));
        }
        *inner.expect("at least one layer")
    }

    #[test]
    fn repeated_causes_are_said_once() {
        // The shape of tonic's error for a refused connection.
        let e = chain(&[
            "transport error",
            "tcp connect error",
            "tcp connect error",
            "Connection refused (os error 111)",
        ]);
        assert_eq!(
            error_chain(&e),
            "transport error: tcp connect error: Connection refused (os error 111)"
        );
        let dns = chain(&["transport error", "dns error", "dns error: failed to lookup address"]);
        assert_eq!(
            error_chain(&dns),
            "transport error: dns error: failed to lookup address"
        );
    }

    #[test]
    fn a_cause_already_in_its_parents_text_is_dropped_and_distinct_causes_stay() {
        let e = chain(&["connect failed: Connection refused", "Connection refused"]);
        assert_eq!(error_chain(&e), "connect failed: Connection refused");
        let e = chain(&["a", "b", "c"]);
        assert_eq!(error_chain(&e), "a: b: c");
        assert_eq!(error_chain(&chain(&["only"])), "only");
    }
}
