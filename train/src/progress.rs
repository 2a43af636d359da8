//! Progress bars of the long commands (training, evaluation, refinement comparison, the
//! multi-view run): one style, and lines printed above a bar without tearing it.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `len` steps named `unit` ("it", "frames"): spinner, elapsed time, bar, count,
/// message and ETA. Hidden when `visible` is false (tests, `--quiet` callers).
pub fn bar(len: u64, unit: &str, visible: bool) -> ProgressBar {
    if !visible {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len);
    let template = format!(
        "{{spinner}} [{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} {unit}  {{msg}}  ETA {{eta}}"
    );
    // The template is built from fixed text and a unit name without braces.
    if let Ok(style) = ProgressStyle::with_template(&template) {
        b.set_style(style);
    }
    b
}

/// Prints a line above the progress bar (on stderr, also when the bar is hidden because the
/// output is not a terminal).
pub fn println_above(bar: &ProgressBar, line: String) {
    bar.suspend(|| eprintln!("{line}"));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_count_their_steps_and_hidden_ones_stay_hidden() {
        let b = bar(5, "frames", true);
        assert_eq!(b.length(), Some(5));
        b.inc(2);
        assert_eq!(b.position(), 2);
        assert!(bar(5, "frames", false).is_hidden());
    }
}
