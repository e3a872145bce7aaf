//! Progress bars that show in logs too: on a terminal, indicatif's bar; where stderr is a
//! file or a pipe (a batch job, `2> log`), the same line written out as a plain line, the
//! first time and then at most every [`LOG_EVERY`], so a log shows how far a long run got.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, TermLike};

/// How often a log gets a progress line.
pub const LOG_EVERY: Duration = Duration::from_secs(30);

/// A bar of `len` steps, hidden unless `enabled`; style it as any indicatif bar.
pub fn bar(len: u64, enabled: bool) -> ProgressBar {
    if !enabled {
        ProgressBar::hidden()
    } else if std::io::stderr().is_terminal() {
        ProgressBar::new(len)
    } else {
        ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::term_like(Box::new(LogLines::new(std::io::stderr(), LOG_EVERY))))
    }
}

/// A terminal stand-in that writes each drawn bar as one line, rate-limited.
#[derive(Debug)]
struct LogLines<W: Write + Send + std::fmt::Debug> {
    state: Mutex<LogState<W>>,
    every: Duration,
}

#[derive(Debug)]
struct LogState<W> {
    out: W,
    line: String,
    last: Option<Instant>,
}

impl<W: Write + Send + std::fmt::Debug> LogLines<W> {
    fn new(out: W, every: Duration) -> Self {
        Self { state: Mutex::new(LogState { out, line: String::new(), last: None }), every }
    }

    fn with<T>(&self, f: impl FnOnce(&mut LogState<W>) -> T) -> T {
        f(&mut self.state.lock().unwrap_or_else(std::sync::PoisonError::into_inner))
    }
}

impl<W: Write + Send + std::fmt::Debug> TermLike for LogLines<W> {
    fn width(&self) -> u16 {
        120
    }
    fn move_cursor_up(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }
    fn move_cursor_down(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }
    fn move_cursor_right(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }
    fn move_cursor_left(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }
    fn write_line(&self, s: &str) -> std::io::Result<()> {
        self.write_str(s)
    }
    fn write_str(&self, s: &str) -> std::io::Result<()> {
        self.with(|st| {
            if !st.line.is_empty() && !s.is_empty() {
                st.line.push(' ');
            }
            st.line.push_str(s.trim());
        });
        Ok(())
    }
    fn clear_line(&self) -> std::io::Result<()> {
        self.with(|st| st.line.clear());
        Ok(())
    }
    fn flush(&self) -> std::io::Result<()> {
        let every = self.every;
        self.with(|st| {
            let due = st.last.is_none_or(|t| t.elapsed() >= every);
            let line = std::mem::take(&mut st.line).trim_end().to_string();
            if due && !line.is_empty() {
                st.last = Some(Instant::now());
                writeln!(st.out, "{line}")?;
                st.out.flush()?;
            }
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_gets_the_first_line_and_then_one_per_interval() {
        let log = LogLines::new(Vec::new(), Duration::from_millis(200));
        let draw = |s: &str| {
            log.clear_line().unwrap();
            log.write_str(s).unwrap();
            log.flush().unwrap();
        };
        draw("eval 1/10");
        draw("eval 2/10"); // within the interval: not written
        std::thread::sleep(Duration::from_millis(250));
        draw("eval 3/10");
        let out = log.with(|st| String::from_utf8(st.out.clone()).unwrap());
        assert_eq!(out, "eval 1/10\neval 3/10\n");
    }

    #[test]
    fn a_bar_drawn_to_a_log_writes_its_template() {
        let log = LogLines::new(Vec::new(), Duration::ZERO);
        let shared = std::sync::Arc::new(log);
        #[derive(Debug)]
        struct Shared(std::sync::Arc<LogLines<Vec<u8>>>);
        impl TermLike for Shared {
            fn width(&self) -> u16 {
                self.0.width()
            }
            fn move_cursor_up(&self, n: usize) -> std::io::Result<()> {
                self.0.move_cursor_up(n)
            }
            fn move_cursor_down(&self, n: usize) -> std::io::Result<()> {
                self.0.move_cursor_down(n)
            }
            fn move_cursor_right(&self, n: usize) -> std::io::Result<()> {
                self.0.move_cursor_right(n)
            }
            fn move_cursor_left(&self, n: usize) -> std::io::Result<()> {
                self.0.move_cursor_left(n)
            }
            fn write_line(&self, s: &str) -> std::io::Result<()> {
                self.0.write_line(s)
            }
            fn write_str(&self, s: &str) -> std::io::Result<()> {
                self.0.write_str(s)
            }
            fn clear_line(&self) -> std::io::Result<()> {
                self.0.clear_line()
            }
            fn flush(&self) -> std::io::Result<()> {
                self.0.flush()
            }
        }
        let pb = ProgressBar::with_draw_target(Some(4), ProgressDrawTarget::term_like(Box::new(Shared(shared.clone()))));
        pb.set_style(indicatif::ProgressStyle::with_template("maps {pos}/{len}").unwrap());
        pb.inc(4);
        pb.finish();
        let out = shared.with(|st| String::from_utf8(st.out.clone()).unwrap());
        assert!(out.lines().any(|l| l == "maps 4/4"), "{out:?}");
    }
}
