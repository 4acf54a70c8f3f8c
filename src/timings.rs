//! Wall-clock time per pipeline stage, for `--timings`.

use std::time::{Duration, Instant};

/// Wall-clock time per stage of an estimate, in the order the stages first ran.
#[derive(Clone, Debug, Default)]
pub struct Timings {
    /// Every stage's name and its total time.
    pub stages: Vec<(String, Duration)>,
}

impl Timings {
    /// Run `f`, recording its duration under `name` (durations of a repeated name add up).
    pub fn time<T>(&mut self, name: &str, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = f();
        self.add(name, start.elapsed());
        out
    }

    /// Add `d` to stage `name` (a new stage goes last).
    pub fn add(&mut self, name: &str, d: Duration) {
        if let Some(entry) = self.stages.iter_mut().find(|(n, _)| n == name) {
            entry.1 += d;
        } else {
            self.stages.push((name.to_string(), d));
        }
    }

    /// Add every stage of `other`.
    pub fn merge(&mut self, other: &Timings) {
        for (n, d) in &other.stages {
            self.add(n, *d);
        }
    }

    /// The sum of the stages' times.
    pub fn total(&self) -> Duration {
        self.stages.iter().map(|(_, d)| *d).sum()
    }

    /// One line per stage, `  name  12.3 ms`, then the sum of the stages as the total.
    pub fn report(&self) -> String {
        self.report_with_total(self.total())
    }

    /// [`Self::report`] with the measured wall time as the total: stages that ran side by side
    /// (the likelihood and the edge maps) add up to more than it.
    pub fn report_with_total(&self, total: Duration) -> String {
        let width = self
            .stages
            .iter()
            .map(|(n, _)| n.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let mut s = String::new();
        for (n, d) in &self.stages {
            s.push_str(&format!(
                "  {n:<width$}  {:>9.1} ms\n",
                d.as_secs_f64() * 1e3
            ));
        }
        s.push_str(&format!(
            "  {:<width$}  {:>9.1} ms\n",
            "total",
            total.as_secs_f64() * 1e3
        ));
        s
    }
}
