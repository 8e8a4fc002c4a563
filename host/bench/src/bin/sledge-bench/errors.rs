//! An error as the user reads it: its context and causes, each said once.

/// `{e:#}` without repeats: a cause whose text its context already holds
/// (an I/O error a message quoted, "os error 2" twice) is left out.
pub fn text(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if s.is_empty() || parts.iter().any(|p| p.contains(&s)) {
            continue;
        }
        parts.push(s);
    }
    parts.join(": ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn a_cause_the_message_already_quotes_is_said_once() {
        let io = std::io::Error::from_raw_os_error(2);
        #[derive(Debug, thiserror::Error)]
        #[error("reading x.toml: {0}")]
        struct Quoting(#[source] std::io::Error);
        let e = anyhow::Error::new(Quoting(io)).context("campaign x.toml");
        let t = text(&e);
        assert_eq!(t.matches("os error 2").count(), 1, "{t}");
        assert!(t.starts_with("campaign x.toml: reading x.toml: "), "{t}");
        // Causes that add something stay.
        let e = Err::<(), _>(std::io::Error::other("link lost"))
            .context("connecting to /dev/ttyUSB0")
            .unwrap_err();
        assert_eq!(text(&e), "connecting to /dev/ttyUSB0: link lost");
    }
}
