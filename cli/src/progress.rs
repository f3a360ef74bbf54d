//! Progress bars on stderr (hidden when stderr is not a terminal, e.g. in tests and farms).

use indicatif::{ProgressBar, ProgressStyle};
use std::sync::Mutex;

/// A bar for `total` steps of the stage `label`.
pub fn bar(label: &str, total: usize) -> ProgressBar {
    let b = ProgressBar::new(total as u64);
    b.set_style(
        ProgressStyle::with_template("{prefix:>14} [{bar:32}] {pos}/{len} {elapsed}")
            .expect("template")
            .progress_chars("=> "),
    );
    b.set_prefix(label.to_string());
    b
}

/// The tracker's progress callback, `(stage, done, total)`: one bar per stage, named
/// `prefix: stage`.
pub struct Stages {
    prefix: String,
    current: Mutex<Option<(String, ProgressBar)>>,
}

impl Stages {
    pub fn new(prefix: &str) -> Self {
        Stages {
            prefix: prefix.to_string(),
            current: Mutex::new(None),
        }
    }

    /// Report progress; always returns true (keep going).
    pub fn update(&self, stage: &str, done: usize, total: usize) -> bool {
        let mut cur = self.current.lock().unwrap_or_else(|e| e.into_inner());
        if cur.as_ref().is_none_or(|(s, _)| s != stage) {
            if let Some((_, b)) = cur.take() {
                b.finish();
            }
            *cur = Some((
                stage.to_string(),
                bar(&format!("{} {stage}", self.prefix), total),
            ));
        }
        let (_, b) = cur.as_ref().expect("set above");
        b.set_length(total as u64);
        b.set_position(done as u64);
        if done >= total {
            b.finish();
        }
        true
    }
}
