//! The terminal's two streams, written so that a reader that goes away never costs the run: `println!` panics
//! when stdout is a pipe whose reader has exited (`gprl train … | head -1`, a `tee` that dies), which killed
//! a training run at its first line. Here the first failed write closes the stream for the rest of the
//! process: later lines are dropped, and whatever the process was doing (training, writing its run
//! directory) goes on to its normal end.

use std::fmt;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once a write to stdout failed: nobody reads it any more.
static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);
/// The same for stderr.
static STDERR_CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes `text` to stdout and flushes it (a line reaches a pipe as soon as it is printed, as with
/// `println!`). Returns false, and drops this and every later write, once stdout is closed. Any write error
/// closes it, not only a broken pipe: a line that cannot be printed is not worth stopping a run for.
pub fn out(text: fmt::Arguments<'_>) -> bool {
    write_to(&STDOUT_CLOSED, &mut std::io::stdout().lock(), text)
}

/// [`out`] for stderr.
pub fn err(text: fmt::Arguments<'_>) -> bool {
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
