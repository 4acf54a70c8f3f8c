//! Progress on a terminal: a bar with the elapsed time and an estimate of what is left, drawn
//! only when stderr is a terminal (logs and pipes get plain lines from the callers instead).

/// A progress bar on stderr, hidden when `show` is false or stderr is not a terminal.
pub fn progress_bar(show: bool, len: u64, what: &str) -> indicatif::ProgressBar {
    styled_bar(show, len, what, "{pos}/{len}")
}

/// A progress bar in percent (for work counted in pixels), hidden as [`progress_bar`] is.
pub fn percent_bar(what: &str) -> indicatif::ProgressBar {
    styled_bar(true, 0, what, "{percent:>3}%")
}

fn styled_bar(show: bool, len: u64, what: &str, count: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !show || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "{{prefix}} [{{bar:40}}] {count} {{elapsed_precise}} (eta {{eta}})"
    )) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(what.to_string());
    bar
}
