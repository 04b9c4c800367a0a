//! How a dpx command ends: an error printed as one readable chain with exit
//! status 1, and a closed stdout (`dpx data inspect FILE | head -1`) ending
//! the command quietly with status 0, as Unix tools do.

use std::io::{self, Write};
use std::process::ExitCode;

/// The exit of a command that returned `result`; prints `program: error:
/// ...` and its causes unless the error is a broken pipe.
pub fn report(result: anyhow::Result<()>, program: &str) -> ExitCode {
    let Err(e) = result else {
        return ExitCode::SUCCESS;
    };
    if is_broken_pipe(&e) {
        return ExitCode::SUCCESS;
    }
    let _ = writeln!(io::stderr(), "{program}: error: {e:#}");
    ExitCode::FAILURE
}

/// Whether `e` or one of its causes is a write into a closed pipe.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<io::Error>()
            .is_some_and(|io| io.kind() == io::ErrorKind::BrokenPipe)
    })
}

/// Writes `text` to stdout and flushes it, so that a closed pipe is an
/// error the command returns (and [`report`] ends quietly), not a panic.
pub fn print(text: &str) -> io::Result<()> {
    let mut out = io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
}

/// [`print`] with a line end.
pub fn println(text: &str) -> io::Result<()> {
    let mut out = io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.write_all(b"\n")?;
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_pipe_is_found_under_context() {
        let pipe = io::Error::new(io::ErrorKind::BrokenPipe, "closed");
        let e = anyhow::Error::new(pipe).context("printing the table");
        assert!(is_broken_pipe(&e));
        let other = anyhow::Error::new(io::Error::other("disk full")).context("writing");
        assert!(!is_broken_pipe(&other));
        assert_eq!(report(Err(e), "dpx"), ExitCode::SUCCESS);
        assert_eq!(report(Err(other), "dpx"), ExitCode::FAILURE);
    }
}
