//! Text for the person at the terminal, on stdout and stderr, that cannot fail: a line that
//! cannot be written (the reader of a pipe has left, as in `robcap tune … | head -1`; a
//! closed terminal) is dropped and the command goes on, so its work and its output files are
//! not lost to a reader that stopped reading. `println!` and its kin panic there instead.
//! The logs go through the same lossy stderr ([`LossyStderr`], audit H3).

use std::io::Write;

/// `println!` that cannot panic.
macro_rules! outln {
    () => {
        $crate::console::stdout(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::console::stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` that cannot panic.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::console::stdout(format_args!($($arg)*))
    };
}

/// `eprintln!` that cannot panic.
macro_rules! errln {
    () => {
        $crate::console::stderr(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::console::stderr(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `eprint!` that cannot panic (progress lines redrawn with `\r`).
macro_rules! err {
    ($($arg:tt)*) => {
        $crate::console::stderr(format_args!($($arg)*))
    };
}

pub(crate) fn stdout(text: std::fmt::Arguments) {
    let mut o = std::io::stdout().lock();
    let _ = o.write_fmt(text).and_then(|()| o.flush());
}

pub(crate) fn stderr(text: std::fmt::Arguments) {
    // the lock for the whole text: a progress line is not cut by a log line
    let _ = std::io::stderr().lock().write_fmt(text);
}

/// The logs' stderr, which never fails: a log line that cannot be written (a closed pipe, a
/// dead launcher) is dropped, so logging can never panic or stop the daemon from bringing the
/// arm to rest (audit H3).
pub(crate) struct LossyStderr;

impl Write for LossyStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let _ = std::io::stderr().write_all(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        let _ = std::io::stderr().flush();
        Ok(())
    }
}
