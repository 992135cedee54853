//! Progress on the terminal for every step a person waits for: a bar when the amount
//! of work is known, a spinner with the elapsed time when it is not. Both go to
//! stderr and vanish when stderr is not a terminal (indicatif's rule), so logs and
//! CI output stay clean.

use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps labelled `what`, with rate, ETA and a message slot.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template(&format!("{what} {{bar:40}} {{pos}}/{{len}} ({{per_sec}}, ETA {{eta}}) {{msg}}"))
    {
        bar.set_style(style);
    }
    bar
}

/// A spinner labelled `what` that shows the elapsed time, for work of unknown length.
pub fn spinner(what: &str) -> ProgressBar {
    let spinner = ProgressBar::new_spinner();
    if let Ok(style) = ProgressStyle::with_template(&format!("{{spinner}} {what} ({{elapsed}}) {{msg}}")) {
        spinner.set_style(style);
    }
    spinner.enable_steady_tick(Duration::from_millis(200));
    spinner
}

/// `n` and the noun for it, `one` or `many` ("1 method", "2 methods").
pub fn count(n: usize, one: &str, many: &str) -> String {
    if n == 1 { format!("1 {one}") } else { format!("{n} {many}") }
}

#[cfg(test)]
mod tests {
    #[test]
    fn one_is_singular() {
        assert_eq!(super::count(1, "method", "methods"), "1 method");
        assert_eq!(super::count(0, "triangle", "triangles"), "0 triangles");
        assert_eq!(super::count(3, "vertex", "vertices"), "3 vertices");
    }
}
