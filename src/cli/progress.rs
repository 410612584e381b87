//! Progress on stderr: an indicatif bar when stderr is a terminal, plain lines otherwise (CI logs).

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Mutex;

/// A progress reporter for one named task at a time.
pub struct Progress {
    bar: Option<ProgressBar>,
    state: Mutex<(String, usize)>,
    quiet: bool,
}

impl Progress {
    /// A bar on a terminal, lines elsewhere; nothing at all when `quiet`.
    pub fn new(quiet: bool) -> Progress {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let b = ProgressBar::new(0);
            b.set_style(
                ProgressStyle::with_template(
                    "{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({elapsed})",
                )
                .expect("a valid template")
                .progress_chars("=> "),
            );
            b
        });
        Progress {
            bar,
            state: Mutex::new((String::new(), 0)),
            quiet,
        }
    }

    /// Reports `done` of `total` for task `name`.
    pub fn update(&self, name: &str, done: usize, total: usize) {
        if self.quiet {
            return;
        }
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(b) = &self.bar {
            if st.0 != name {
                b.set_prefix(name.to_string());
                b.set_length(total as u64);
                st.0 = name.to_string();
            }
            b.set_position(done as u64);
            return;
        }
        // Plain lines: at the start, each quarter, and the end of a task.
        let quarter = (total / 4).max(1);
        if st.0 != name {
            *st = (name.to_string(), 0);
            eprintln!("{name}: 0/{total}");
        }
        if done == total || done / quarter > st.1 {
            st.1 = done / quarter;
            eprintln!("{name}: {done}/{total}");
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
