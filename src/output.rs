//! Writing to standard output without panicking: `print!` panics when the reader has gone
//! (`quama-dose completions bash | head -1`) or the disk is full (`> /dev/full`).

use std::io::Write;

/// Writes `text` to standard output and flushes it. A reader that closed the pipe ends the
/// output quietly (nothing more is wanted); any other failure is an error that says what
/// could not be written.
pub fn print(text: &str) -> anyhow::Result<()> {
    print_bytes(text.as_bytes())
}

/// [`print`] for bytes.
pub fn print_bytes(bytes: &[u8]) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(bytes).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(anyhow::anyhow!("cannot write to standard output: {e}")),
    }
}
