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
    // The template is built from fixed text and a unit name (tested to parse): a template
    // indicatif refused would leave the bar in its default style.
    if let Ok(style) = ProgressStyle::with_template(&template(unit)) {
        b.set_style(style);
    }
    b
}

/// The bar's indicatif template for steps named `unit`.
fn template(unit: &str) -> String {
    format!(
        "{{spinner}} [{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} {unit}  {{msg}}  ETA {{eta}}"
    )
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
    fn the_template_parses_for_every_unit_and_names_it() {
        for unit in ["it", "frames", "instances", "scenes"] {
            let t = template(unit);
            assert!(ProgressStyle::with_template(&t).is_ok(), "{t}");
            assert!(t.contains(&format!("{{pos}}/{{len}} {unit} ")), "{t}");
        }
        assert!(bar(5, "frames", false).is_hidden());
    }
}
