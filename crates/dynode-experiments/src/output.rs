//! The CLI's standard output. A failed print never aborts a command: `dynode reproduce ... |
//! head -1` still writes every file. A closed pipe (EPIPE; Rust ignores SIGPIPE, so writes
//! return it) silences the remaining prints and is not an error; any other write error (a full
//! disk, `> /dev/full`) silences them too and is reported by [`Output::finish`] once the command
//! is done.

use std::fmt;
use std::io::{ErrorKind, Write};

/// Where a command's lines go (stdout in the binary, a buffer in tests).
pub struct Output<'w> {
    w: &'w mut dyn Write,
    /// Whether the reader went away (EPIPE): later lines are dropped.
    closed: bool,
    /// The first other write error: later lines are dropped, [`Output::finish`] returns it.
    error: Option<std::io::Error>,
}

/// Writing to stdout failed for another reason than a closed pipe.
#[derive(Debug, thiserror::Error)]
#[error("writing to stdout")]
pub struct OutputError(#[source] pub std::io::Error);

impl<'w> Output<'w> {
    /// Lines go to `w`.
    pub fn new(w: &'w mut dyn Write) -> Self {
        Output {
            w,
            closed: false,
            error: None,
        }
    }

    /// Writes `args` and a newline, unless the output is closed or failed before.
    pub fn line(&mut self, args: fmt::Arguments<'_>) {
        self.write(format_args!("{args}\n"));
    }

    /// Writes `args` as they are (no newline added).
    pub fn write(&mut self, args: fmt::Arguments<'_>) {
        if self.closed || self.error.is_some() {
            return;
        }
        // One write per line: a line is either written or dropped whole.
        let text = args.to_string();
        let r = self
            .w
            .write_all(text.as_bytes())
            .and_then(|()| self.w.flush());
        self.record(r);
    }

    fn record(&mut self, r: std::io::Result<()>) {
        match r {
            Ok(()) => {}
            Err(e) if e.kind() == ErrorKind::BrokenPipe => self.closed = true,
            Err(e) => self.error = Some(e),
        }
    }

    /// Whether the reader closed the pipe (the remaining lines were dropped).
    pub fn closed(&self) -> bool {
        self.closed
    }

    /// Flushes; the first write error other than a closed pipe, if any.
    pub fn finish(mut self) -> Result<(), OutputError> {
        if !self.closed && self.error.is_none() {
            let r = self.w.flush();
            self.record(r);
        }
        self.error.map_or(Ok(()), |e| Err(OutputError(e)))
    }
}

/// `outln!(out, "...", args)`: one line to an [`Output`].
#[macro_export]
macro_rules! outln {
    ($out:expr, $($arg:tt)*) => {
        $out.line(format_args!($($arg)*))
    };
}

/// Writes a line to stderr, ignoring failures (a closed or full stderr must not turn a
/// message into a panic, which `eprintln!` would).
pub fn note(args: fmt::Arguments<'_>) {
    let _ = writeln!(std::io::stderr().lock(), "{args}");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer failing with `kind` after `ok` successful writes.
    struct Failing {
        ok: usize,
        kind: ErrorKind,
        written: Vec<u8>,
    }

    impl Write for Failing {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.ok == 0 {
                return Err(self.kind.into());
            }
            self.ok -= 1;
            self.written.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_closed_pipe_silences_later_lines_without_an_error() {
        let mut w = Failing {
            ok: 1,
            kind: ErrorKind::BrokenPipe,
            written: Vec::new(),
        };
        let mut out = Output::new(&mut w);
        outln!(out, "one {}", 1);
        outln!(out, "two");
        outln!(out, "three");
        assert!(out.closed());
        out.finish().unwrap();
        assert_eq!(w.written, b"one 1\n");
    }

    #[test]
    fn other_write_errors_are_reported_at_the_end() {
        let mut w = Failing {
            ok: 0,
            kind: ErrorKind::StorageFull,
            written: Vec::new(),
        };
        let mut out = Output::new(&mut w);
        outln!(out, "one");
        outln!(out, "two");
        let e = out.finish().unwrap_err();
        assert_eq!(e.0.kind(), ErrorKind::StorageFull);
        assert_eq!(e.to_string(), "writing to stdout");
    }
}
