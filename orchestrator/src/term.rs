//! Printing to stdout from a command whose output may go into a pipe that closes early
//! (`shoal check x.toml | head`): the program then ends quietly with the status a SIGPIPE death
//! gives (141), as Unix tools do, instead of panicking in `println!`.

use std::fmt;
use std::io::{ErrorKind, Write};

/// `println!` for stdout that ends the program quietly once stdout is closed.
#[macro_export]
macro_rules! out {
    () => {
        $crate::term::write(format_args!(""), true)
    };
    ($($arg:tt)*) => {
        $crate::term::write(format_args!($($arg)*), true)
    };
}

/// `print!` for stdout that ends the program quietly once stdout is closed.
#[macro_export]
macro_rules! out_nolf {
    ($($arg:tt)*) => {
        $crate::term::write(format_args!($($arg)*), false)
    };
}

pub use crate::{out, out_nolf};

/// Write `args` (and a newline) to stdout and flush; a closed pipe exits with 141.
pub fn write(args: fmt::Arguments<'_>, newline: bool) {
    let mut stdout = std::io::stdout().lock();
    let written = stdout
        .write_fmt(args)
        .and_then(|()| {
            if newline {
                stdout.write_all(b"\n")
            } else {
                Ok(())
            }
        })
        .and_then(|()| stdout.flush());
    if let Err(e) = written
        && e.kind() == ErrorKind::BrokenPipe
    {
        std::process::exit(141);
    }
}
