//! Progress of a long run: a bar with steps/s, ETA and the latest evaluation on a terminal;
//! plain periodic lines otherwise (CI logs, `nohup`). Every line also goes to the run's log.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

pub struct Progress {
    bar: Option<ProgressBar>,
    total: usize,
    start: Instant,
    last_line: Instant,
    every: Duration,
    latest_eval: Option<(f64, f64)>,
}

impl Progress {
    /// A bar when stderr is a terminal, else a line every `every_s` seconds.
    pub fn new(total: usize, every_s: f64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total as u64);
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
            total,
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
            None if self.last_line.elapsed() >= self.every => {
                self.last_line = Instant::now();
                let secs = self.start.elapsed().as_secs_f64();
                let rate = step as f64 / secs.max(1e-9);
                let eta = (self.total.saturating_sub(step)) as f64 / rate.max(1e-9);
                let eval = self
                    .latest_eval
                    .map(|(m, s)| format!("  last eval {m:.1} ± {s:.1}"))
                    .unwrap_or_default();
                self.line(&format!(
                    "step {step}/{} ({:.0} %)  {rate:.0} steps/s  ETA {eta:.0} s{eval}",
                    self.total,
                    100.0 * step as f64 / self.total as f64
                ));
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
            None => eprintln!("{text}"),
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
