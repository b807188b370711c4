//! An error and its causes as one line: how the CLI prints an error, the
//! text of a Python exception, and what an error becomes when it must
//! travel as text (over the worker protocol, into a message field).
//!
//! Every error of the workspace says in its `Display` what happened and
//! leaves why to its `source()`, so the full story is the chain, and
//! nothing in it repeats: [`chain`] joins the messages as they are.
//! [`repeated_cause`] finds an error that breaks that rule (each crate's
//! tests run it over their errors).
//!
//! ```
//! #[derive(Debug, thiserror::Error)]
//! #[error("reading x.csv")]
//! struct Reading(#[source] std::io::Error);
//! let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
//! assert_eq!(error_text::chain(&Reading(io)), "reading x.csv: no such file");
//! ```

use std::error::Error;

/// `e` and its causes (`source()`, transitively), joined by ": ".
pub fn chain(e: &(dyn Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

/// The first error in `e`'s chain whose message contains its cause's
/// message (`Display` printing what `source()` also gives, so [`chain`]
/// would show it twice), as `(message, cause's message)`; `None` when the
/// chain is clean.
pub fn repeated_cause(e: &(dyn Error + 'static)) -> Option<(String, String)> {
    let mut current = e;
    while let Some(cause) = current.source() {
        let (text, because) = (current.to_string(), cause.to_string());
        if !because.is_empty() && text.contains(&because) {
            return Some((text, because));
        }
        current = cause;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("simulating")]
    struct Simulating(#[source] Reading);

    #[derive(Debug, thiserror::Error)]
    #[error("reading x.csv")]
    struct Reading(#[source] std::io::Error);

    #[derive(Debug, thiserror::Error)]
    #[error("reading x.csv: {0}")]
    struct ReadingTwice(#[source] std::io::Error);

    fn not_found() -> std::io::Error {
        std::io::Error::new(std::io::ErrorKind::NotFound, "no such file")
    }

    #[test]
    fn the_chain_joins_every_cause_once() {
        let e = Simulating(Reading(not_found()));
        assert_eq!(chain(&e), "simulating: reading x.csv: no such file");
        assert_eq!(repeated_cause(&e), None);
    }

    #[test]
    fn an_error_printing_its_source_is_found() {
        let e = ReadingTwice(not_found());
        assert_eq!(
            repeated_cause(&e),
            Some(("reading x.csv: no such file".into(), "no such file".into()))
        );
    }
}
