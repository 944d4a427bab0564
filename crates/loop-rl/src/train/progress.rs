//! Progress of a long run: a bar with steps/s, ETA and the latest evaluation on a terminal;
//! plain periodic lines otherwise (CI logs, `nohup`). Every line also goes to the run's log.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

pub struct Progress {
    bar: Option<ProgressBar>,
    /// False: lines go to the log only (a binding draws its own progress).
    print: bool,
    total: usize,
    // The step this process started at (a resumed run's checkpoint): rates count from here.
    first_step: usize,
    start: Instant,
    last_line: Instant,
    every: Duration,
    latest_eval: Option<(f64, f64)>,
}

impl Progress {
    /// A bar when stderr is a terminal, else a line every `every_s` seconds; `first_step` is
    /// where this process starts (0, or a resumed run's checkpoint step). With `print` false
    /// nothing goes to stderr, every line to the log only.
    pub fn new(total: usize, first_step: usize, every_s: f64, print: bool) -> Self {
        let bar = (print && std::io::stderr().is_terminal()).then(|| {
            let bar = ProgressBar::new(total as u64).with_position(first_step as u64);
            // indicatif's rate and ETA count from here, not from step 0.
            bar.reset_eta();
            bar.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {pos}/{len} steps  {per_sec}  ETA {eta}  {msg}",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            bar
        });
        Self {
            bar,
            print,
            total,
            first_step,
            start: Instant::now(),
            last_line: Instant::now(),
            every: Duration::from_secs_f64(every_s),
            latest_eval: None,
        }
    }

    /// Advances to `step` environment steps.
    pub fn tick(&mut self, step: usize) {
        match &self.bar {
            Some(bar) => bar.set_position(step as u64),
            None if self.print && self.last_line.elapsed() >= self.every => {
                self.last_line = Instant::now();
                let secs = self.start.elapsed().as_secs_f64();
                let text = progress_line(step, self.total, self.first_step, secs, self.latest_eval);
                self.line(&text);
            }
            None => {}
        }
    }

    /// Records an evaluation and prints it.
    pub fn eval(&mut self, step: usize, mean: f64, std: f64) {
        self.latest_eval = Some((mean, std));
        if let Some(bar) = &self.bar {
            bar.set_message(format!("eval {mean:.1} ± {std:.1}"));
        }
        self.line(&format!("eval at step {step}: return {mean:.2} ± {std:.2}"));
    }

    /// A line above the bar (or on stderr), also written to the log.
    pub fn line(&self, text: &str) {
        tracing::info!("{text}");
        match &self.bar {
            Some(bar) => bar.println(text),
            None if self.print => eprintln!("{text}"),
            None => {}
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// Lines of a loop whose length is not known ahead (a model fit's epochs): the first line at
/// once, then at most one every `every_s` seconds; the last line held back comes from `flush`,
/// so the final epoch always shows.
pub struct LineThrottle {
    every: Duration,
    last: Option<Instant>,
    held: Option<String>,
}

impl LineThrottle {
    pub fn new(every_s: f64) -> Self {
        Self {
            every: Duration::from_secs_f64(every_s),
            last: None,
            held: None,
        }
    }

    /// `line` when it is due (the first, or `every_s` after the last one given); else holds it.
    pub fn offer(&mut self, line: String) -> Option<String> {
        if self.last.is_none_or(|t| t.elapsed() >= self.every) {
            self.last = Some(Instant::now());
            self.held = None;
            Some(line)
        } else {
            self.held = Some(line);
            None
        }
    }

    /// The last line held back, if any.
    pub fn flush(&mut self) -> Option<String> {
        self.held.take()
    }
}

/// The periodic line: the rate counts the steps this process ran (`step - first_step`) in
/// `secs`, so a resumed run does not credit the checkpoint's steps to this process. Rates under
/// 10 keep a decimal (a LOOP run on MuJoCo makes 2–5 steps/s); the ETA reads as a clock.
fn progress_line(
    step: usize,
    total: usize,
    first_step: usize,
    secs: f64,
    latest_eval: Option<(f64, f64)>,
) -> String {
    let rate = step.saturating_sub(first_step) as f64 / secs.max(1e-9);
    let rate_text = if rate < 9.95 {
        format!("{rate:.1}")
    } else {
        format!("{rate:.0}")
    };
    let eta = if rate > 0.0 {
        clock(total.saturating_sub(step) as f64 / rate)
    } else {
        "?".into()
    };
    let eval = latest_eval
        .map(|(m, s)| format!("  last eval {m:.1} ± {s:.1}"))
        .unwrap_or_default();
    format!(
        "step {step}/{total} ({:.0} %)  {rate_text} steps/s  ETA {eta}{eval}",
        100.0 * step as f64 / total as f64
    )
}

/// Seconds as `M:SS`, or `H:MM:SS` from an hour on.
fn clock(secs: f64) -> String {
    let s = secs.round() as u64;
    let (h, m, s) = (s / 3600, s / 60 % 60, s % 60);
    if h > 0 {
        format!("{h}:{m:02}:{s:02}")
    } else {
        format!("{m}:{s:02}")
    }
}

#[cfg(test)]
mod tests {
    use super::{LineThrottle, progress_line};

    #[test]
    fn a_throttle_gives_the_first_line_then_holds_until_due_and_flushes_the_last() {
        let mut slow = LineThrottle::new(3600.0);
        assert_eq!(slow.offer("a".into()).as_deref(), Some("a"));
        assert_eq!(slow.offer("b".into()), None);
        assert_eq!(slow.offer("c".into()), None);
        assert_eq!(slow.flush().as_deref(), Some("c"));
        assert_eq!(slow.flush(), None);
        // Due every time: nothing is held back, so nothing is printed twice.
        let mut every = LineThrottle::new(0.0);
        for line in ["a", "b"] {
            assert_eq!(every.offer(line.into()).as_deref(), Some(line));
        }
        assert_eq!(every.flush(), None);
    }

    #[test]
    fn a_resumed_run_counts_its_rate_from_the_checkpoint_step() {
        // 500 steps in 100 s after resuming at 22 500: 5 steps/s, 7000 steps (1400 s) to go.
        let line = progress_line(23_000, 30_000, 22_500, 100.0, Some((1418.4, 0.0)));
        assert_eq!(
            line,
            "step 23000/30000 (77 %)  5.0 steps/s  ETA 23:20  last eval 1418.4 ± 0.0"
        );
        let fresh = progress_line(500, 1000, 0, 100.0, None);
        assert_eq!(fresh, "step 500/1000 (50 %)  5.0 steps/s  ETA 1:40");
        // A slow run: 3600 steps in 1500 s is 2.4 steps/s, 26 400 steps (11 000 s) to go.
        let slow = progress_line(3600, 30_000, 0, 1500.0, None);
        assert_eq!(slow, "step 3600/30000 (12 %)  2.4 steps/s  ETA 3:03:20");
        // A fast one keeps whole steps; no step yet has no ETA.
        let fast = progress_line(5000, 10_000, 0, 10.0, None);
        assert_eq!(fast, "step 5000/10000 (50 %)  500 steps/s  ETA 0:10");
        let none = progress_line(100, 1000, 100, 5.0, None);
        assert_eq!(none, "step 100/1000 (10 %)  0.0 steps/s  ETA ?");
    }
}
