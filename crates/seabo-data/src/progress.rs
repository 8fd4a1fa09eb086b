//! Progress bars (indicatif) that stay silent when asked to or when stderr is not a terminal.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Hands out progress bars; [`Progress::hidden`] gives bars that draw nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Progress {
    visible: bool,
}

impl Progress {
    /// Bars drawn on stderr (indicatif hides them itself when stderr is not a terminal).
    pub fn stderr() -> Self {
        Self { visible: true }
    }
    /// No bars.
    pub fn hidden() -> Self {
        Self { visible: false }
    }
    /// A bar of `len` units with a message.
    pub fn bar(&self, len: u64, msg: &'static str) -> ProgressBar {
        if !self.visible {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template("{msg:>18} [{bar:30}] {pos}/{len} ({elapsed}, eta {eta})")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        bar.set_message(msg);
        bar
    }
}
