//! The terminal: a live progress line that log lines do not break. A log line first clears the
//! progress line, then is written whole, then the progress line is drawn again below it.

use std::io::Write;
use std::sync::Mutex;

/// The progress text on screen, if any.
static PROGRESS: Mutex<Option<String>> = Mutex::new(None);

const CLEAR_LINE: &[u8] = b"\r\x1b[2K";

/// Draws (or redraws) the progress line.
pub fn show_progress(text: String) {
    let mut p = PROGRESS.lock().unwrap_or_else(|e| e.into_inner());
    let mut err = std::io::stderr().lock();
    let _ = err.write_all(CLEAR_LINE);
    let _ = err.write_all(text.as_bytes());
    let _ = err.flush();
    *p = Some(text);
}

/// Ends the progress line: what it last showed stays, followed by a newline.
pub fn end_progress() {
    let mut p = PROGRESS.lock().unwrap_or_else(|e| e.into_inner());
    if p.take().is_some() {
        let _ = std::io::stderr().lock().write_all(b"\n");
    }
}

/// The `tracing` writer: each log event is buffered, then written in one piece between clearing
/// and redrawing the progress line.
#[derive(Debug, Clone, Copy, Default)]
pub struct LogWriter;

/// One log event being formatted.
#[derive(Debug, Default)]
pub struct LogLine(Vec<u8>);

impl Write for LogLine {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Drop for LogLine {
    fn drop(&mut self) {
        if self.0.is_empty() {
            return;
        }
        let p = PROGRESS.lock().unwrap_or_else(|e| e.into_inner());
        let mut err = std::io::stderr().lock();
        if p.is_some() {
            let _ = err.write_all(CLEAR_LINE);
        }
        let _ = err.write_all(&self.0);
        if let Some(text) = p.as_ref() {
            let _ = err.write_all(text.as_bytes());
        }
        let _ = err.flush();
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LogWriter {
    type Writer = LogLine;

    fn make_writer(&'a self) -> Self::Writer {
        LogLine::default()
    }
}
