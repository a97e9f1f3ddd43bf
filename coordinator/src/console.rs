//! The terminal's two streams, written so that a reader that goes away never costs the run: `println!` panics
//! when stdout is a pipe whose reader has exited (`gprl train … | head -1`, a `tee` that dies), which killed
//! a training run at its first line. Here the first failed write closes the stream for the rest of the
//! process: later lines are dropped, and whatever the process was doing (training, writing its run
//! directory) goes on to its normal end.

use std::fmt;
use std::io::Write;
use std::sync::RwLock;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once a write to stdout failed: nobody reads it any more.
static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);
/// The same for stderr.
static STDERR_CLOSED: AtomicBool = AtomicBool::new(false);

/// Which of the terminal's streams a line was meant for, as a [`Sink`] receives it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// Standard output: results and messages.
    Out,
    /// Standard error: warnings, errors, addresses.
    Err,
    /// The run's current state (a generation's line), which the next one replaces: a host that can redraw a
    /// line (a notebook, a terminal) shows only the latest.
    Status,
}

/// Where lines go instead of the process's streams while a host has redirected them ([`redirect`]): the Python
/// package, whose users read a notebook's cell, not the kernel's stdout.
pub type Sink = Box<dyn Fn(Stream, &str) + Send + Sync>;

/// The redirect, when one is installed; `None`: the process's own stdout and stderr. Written only by
/// [`redirect`]; read by every line printed.
static SINK: RwLock<Option<Sink>> = RwLock::new(None);

/// Sends every later line to `sink` (`None`: back to stdout and stderr) and returns the redirect it replaces.
pub fn redirect(sink: Option<Sink>) -> Option<Sink> {
    let mut slot = SINK.write().unwrap_or_else(|poisoned| poisoned.into_inner());
    std::mem::replace(&mut *slot, sink)
}

/// Gives `text` to the redirect, if one is installed; false when there is none.
fn to_sink(stream: Stream, text: fmt::Arguments<'_>) -> bool {
    let slot = SINK.read().unwrap_or_else(|poisoned| poisoned.into_inner());
    match slot.as_ref() {
        Some(sink) => {
            sink(stream, &text.to_string());
            true
        }
        None => false,
    }
}

/// A generation's line ([`Stream::Status`]): to the redirect, or else stdout as a line of its own.
pub fn status(text: fmt::Arguments<'_>) -> bool {
    to_sink(Stream::Status, text) || out(format_args!("{text}\n"))
}

/// Writes `text` to stdout and flushes it (a line reaches a pipe as soon as it is printed, as with
/// `println!`). Returns false, and drops this and every later write, once stdout is closed. Any write error
/// closes it, not only a broken pipe: a line that cannot be printed is not worth stopping a run for.
pub fn out(text: fmt::Arguments<'_>) -> bool {
    if to_sink(Stream::Out, text) {
        return true;
    }
    write_to(&STDOUT_CLOSED, &mut std::io::stdout().lock(), text)
}

/// [`out`] for stderr.
pub fn err(text: fmt::Arguments<'_>) -> bool {
    if to_sink(Stream::Err, text) {
        return true;
    }
    write_to(&STDERR_CLOSED, &mut std::io::stderr().lock(), text)
}

/// Writes to `w` unless `closed`, which a failure sets.
fn write_to(closed: &AtomicBool, w: &mut dyn Write, text: fmt::Arguments<'_>) -> bool {
    if closed.load(Ordering::Relaxed) {
        return false;
    }
    if w.write_fmt(text).and_then(|()| w.flush()).is_err() {
        closed.store(true, Ordering::Relaxed);
        return false;
    }
    true
}

/// `println!` that survives a closed stdout ([`out`]).
macro_rules! outln {
    () => {
        $crate::console::outln!("")
    };
    ($($arg:tt)*) => {
        {
            $crate::console::out(format_args!("{}\n", format_args!($($arg)*)));
        }
    };
}

/// `print!` that survives a closed stdout ([`out`]).
macro_rules! outp {
    ($($arg:tt)*) => {
        {
            $crate::console::out(format_args!($($arg)*));
        }
    };
}

/// `eprintln!` that survives a closed stderr ([`err`]).
macro_rules! errln {
    ($($arg:tt)*) => {
        {
            $crate::console::err(format_args!("{}\n", format_args!($($arg)*)));
        }
    };
}

pub(crate) use {errln, outln, outp};

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer whose reader has gone, counting the writes it was asked for.
    struct Gone(usize);

    impl Write for Gone {
        fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
            self.0 += 1;
            Err(std::io::ErrorKind::BrokenPipe.into())
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn the_first_failed_write_closes_the_stream_and_later_ones_are_not_tried() {
        let closed = AtomicBool::new(false);
        let mut w = Gone(0);
        assert!(!write_to(&closed, &mut w, format_args!("a\n")));
        assert!(closed.load(Ordering::Relaxed));
        let tried = w.0;
        assert!(!write_to(&closed, &mut w, format_args!("b\n")));
        assert_eq!(w.0, tried, "a closed stream is not written again");

        let open = AtomicBool::new(false);
        let mut buf = Vec::new();
        assert!(write_to(&open, &mut buf, format_args!("x {}\n", 1)));
        assert_eq!(buf, b"x 1\n");
    }
}
